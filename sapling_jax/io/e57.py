"""E57 (ASTM E2807) point clouds, the usual export of terrestrial laser scanners, through ``pye57``.

Every scan of the file is read (Cartesian or spherical records, invalid returns dropped) and mapped into
the file's common frame by its pose, ``p = R(q) p_scan + t``; the scans are concatenated. Colour is
scaled by the scan's ``colorLimits`` (0–255 when the file gives none) into [0, 1]; intensity becomes the
field ``intensity`` and the scan index the field ``scan``. Reading only: the project writes PLY/PCD/LAS.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .cloud import Cloud
from .errors import InputError


def _color_max(header) -> float:
    try:
        limits = header.node["colorLimits"]
        return float(max(limits[f"color{c}Maximum"].value() for c in ("Red", "Green", "Blue")))
    except Exception:  # libE57 raises its own E57Exception for an undefined child; no limits means 8 bit
        return 255.0


def read_e57(path: str | Path) -> Cloud:
    """All scans of an E57 file in its common frame, as one :class:`Cloud`."""
    path = Path(path)
    try:
        import pye57  # optional (extra ``e57``): only this reader needs libE57Format
    except ImportError:
        raise InputError(path, "reading E57 needs pye57: pip install 'sapling-jax[e57]'") from None
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        e57 = pye57.E57(str(path))
    except Exception as err:  # libE57's E57Exception names the broken structure
        raise InputError(path, f"not a readable E57 file: {err}") from None
    xyz, rgb, intensity, scan = [], [], [], []
    try:
        if e57.scan_count == 0:
            raise InputError(path, "the E57 file holds no scans")
        headers = [e57.get_header(i) for i in range(e57.scan_count)]
        with_rgb = all("colorRed" in h.point_fields for h in headers)
        with_intensity = all("intensity" in h.point_fields for h in headers)
        for i, h in enumerate(headers):
            try:
                d = e57.read_scan(i, colors=with_rgb, intensity=with_intensity, transform=True,
                                  ignore_missing_fields=True)  # the invalid-state field is optional
            except Exception as err:
                raise InputError(path, f"scan {i}: {err}") from None
            p = np.stack([d["cartesianX"], d["cartesianY"], d["cartesianZ"]], 1).astype(np.float64)
            xyz.append(p)
            scan.append(np.full(len(p), i, np.int32))
            if with_rgb:
                c = np.stack([d["colorRed"], d["colorGreen"], d["colorBlue"]], 1).astype(np.float32)
                rgb.append(np.clip(c / _color_max(h), 0.0, 1.0))
            if with_intensity:
                intensity.append(np.asarray(d["intensity"], np.float32))
    finally:
        e57.close()
    pts = np.concatenate(xyz)
    if not np.isfinite(pts).all():
        raise InputError(path, f"{int((~np.isfinite(pts).all(axis=1)).sum())} points have non-finite coordinates")
    fields = {"scan": np.concatenate(scan)}
    if intensity:
        fields["intensity"] = np.concatenate(intensity)
    return Cloud(pts, np.concatenate(rgb) if rgb else None, fields=fields)
