"""LAS/LAZ point clouds through laspy (LAZ via lazrs).

Coordinates are stored as int32 ``X = (x - offset) / scale``. Written with ``scale = 0.1 mm`` and an
integer-metre ``offset`` at the cloud's lower corner, which keeps UTM-sized coordinates lossless to 0.1 mm
(a span up to ±214 km). Colour is 16-bit in LAS (read back in [0, 1]; files holding 8-bit values are
detected by ``max ≤ 255``); ``classification`` ↔ ``labels``; the other non-zero dimensions and the extra
dimensions ↔ ``fields``. A field named like a standard dimension that would not fit it losslessly (a
float ``intensity``) is stored as the extra dimension ``<name>_value`` and renamed back on reading.
"""

from __future__ import annotations

from pathlib import Path

import laspy
import lazrs
import numpy as np

from .atomic import atomic_path
from .cloud import Cloud
from .errors import InputError

SCALE_M = 1e-4
_NOT_FIELDS = {"X", "Y", "Z", "red", "green", "blue", "classification"}
_RENAMED = "_value"
_FIELD_TAG = "field:"


def read_las(path: str | Path) -> Cloud:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    # a corrupt length field makes laspy try to read terabytes: MemoryError means a broken file here
    errors = (laspy.errors.LaspyException, lazrs.LazrsError, ValueError, OSError, EOFError, IndexError, MemoryError)
    try:
        with laspy.open(path) as f:  # the header alone: is the point count possible for this file size?
            h = f.header
        need = h.offset_to_point_data + h.point_count * h.point_format.size
        size = path.stat().st_size
        if (need > size) if not h.are_points_compressed else (need > 50 * size):
            raise InputError(path, f"header claims {h.point_count} points, more than the file holds")
        las = laspy.read(path)
    except errors as e:
        raise InputError(path, f"unreadable LAS/LAZ ({type(e).__name__}): {' '.join(str(e).split())}") from None
    except BaseException as e:  # lazrs turns a Rust panic on corrupt LAZ data into a BaseException
        if type(e).__name__ != "PanicException":
            raise
        raise InputError(path, f"corrupt LAZ data (lazrs: {' '.join(str(e).split())})") from None
    xyz = np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1).astype(np.float64)
    dims = list(las.point_format.dimension_names)
    rgb = None
    if "red" in dims:
        cols = np.stack([np.asarray(las[c]) for c in ("red", "green", "blue")], axis=1)
        rgb = (cols / (255.0 if cols.max(initial=0) <= 255 else 65535.0)).astype(np.float32)
    labels = np.asarray(las.classification).astype(np.int32) if "classification" in dims else None
    extra = set(las.point_format.extra_dimension_names)
    fields = {}
    for d in dims:
        if d in _NOT_FIELDS:
            continue
        v = np.array(las[d])
        if d in extra:
            desc = (las.point_format.dimension_by_name(d).description or "").rstrip("\x00")
            renamed = desc.startswith(_FIELD_TAG) and d == desc[len(_FIELD_TAG):] + _RENAMED
            fields[desc[len(_FIELD_TAG):] if renamed else d] = v
        elif np.any(v != 0):
            fields[d] = v
    if labels is not None and "label" in fields:  # labels too wide for classification went to 'label'
        labels = fields.pop("label").astype(np.int32)
    normals = None
    if all(c in fields for c in ("nx", "ny", "nz")):
        normals = np.stack([fields.pop(c).astype(np.float64) for c in ("nx", "ny", "nz")], axis=1)
    return Cloud(xyz, rgb, labels, normals, fields)


def las_offsets(xyz: np.ndarray, scale: float = SCALE_M) -> np.ndarray:
    """Integer-metre offsets at the lower corner; ValueError if the span overflows int32 at ``scale``."""
    lo = np.floor(xyz.min(axis=0)) if len(xyz) else np.zeros(3)
    if len(xyz) and np.any((xyz.max(axis=0) - lo) / scale > 2**31 - 1):
        raise ValueError(f"cloud spans more than {(2**31 - 1) * scale:.0f} m: not representable at {scale} m")
    return lo


def write_las(path: str | Path, cloud: Cloud) -> Path:
    """LAS 1.4 (point format 7 with colour, 6 without); ``.laz`` is compressed with lazrs."""
    point_format = 7 if cloud.rgb is not None else 6
    header = laspy.LasHeader(point_format=point_format, version="1.4")
    header.scales = np.full(3, SCALE_M)
    header.offsets = las_offsets(cloud.xyz)
    standard = set(header.point_format.dimension_names)
    fields = dict(cloud.fields)
    labels = cloud.labels
    if labels is not None and (labels.min(initial=0) < 0 or labels.max(initial=0) > 255):
        fields["label"], labels = labels, None  # classification is 8-bit
    if cloud.normals is not None:
        fields.update({c: cloud.normals[:, k] for k, c in enumerate(("nx", "ny", "nz"))})
    on_disk = {}
    for name, v in fields.items():
        v = np.asarray(v)
        if v.ndim != 1:
            raise ValueError(f"LAS dimensions are scalar; field {name!r} has shape {v.shape}")
        if name in standard:
            target = np.dtype(laspy.PointFormat(point_format).dimension_by_name(name).dtype)
            if np.array_equal(v.astype(target), v):
                on_disk[name] = name
                continue
            on_disk[name] = f"{name}{_RENAMED}"  # e.g. float intensity: an extra dimension, renamed back on read
        else:
            on_disk[name] = name
        header.add_extra_dim(laspy.ExtraBytesParams(name=on_disk[name], type=v.dtype,
                                                    description=f"{_FIELD_TAG}{name}"[:32]))
    las = laspy.LasData(header)
    las.x, las.y, las.z = cloud.xyz[:, 0], cloud.xyz[:, 1], cloud.xyz[:, 2]
    if cloud.rgb is not None:
        rgb16 = np.clip(np.round(cloud.rgb.astype(np.float64) * 65535), 0, 65535).astype(np.uint16)
        las.red, las.green, las.blue = rgb16[:, 0], rgb16[:, 1], rgb16[:, 2]
    if labels is not None:
        las.classification = labels.astype(np.uint8)
    for name, v in fields.items():
        las[on_disk[name]] = np.asarray(v).astype(las[on_disk[name]].dtype) if on_disk[name] == name else v
    with atomic_path(path) as tmp:
        las.write(str(tmp))
    return Path(path)
