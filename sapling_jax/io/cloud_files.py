"""Cloud files by extension: ``.ply .pcd .xyz .las .laz`` (and ``.e57``, read only)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .cloud import Cloud
from .e57 import read_e57
from .errors import InputError
from .las import read_las, write_las
from .pcd import read_pcd, write_pcd
from .ply import read_ply, write_ply
from .xyz import read_xyz, write_xyz

_READERS = {".ply": read_ply, ".pcd": read_pcd, ".xyz": read_xyz, ".las": read_las, ".laz": read_las,
            ".e57": read_e57}
_WRITERS = {".ply": write_ply, ".pcd": write_pcd, ".xyz": write_xyz, ".las": write_las, ".laz": write_las}


def read_cloud(path: str | Path) -> Cloud:
    """Read a point cloud; the format is chosen by the file extension."""
    path = Path(path)
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise InputError(path, f"unknown cloud extension {path.suffix!r}; expected one of {sorted(_READERS)}")
    return reader(path)


def read_map_near(path: str | Path, lo_xy, hi_xy, offset=None, margin_m: float = 1.0,
                  min_points: int = 10) -> np.ndarray:
    """The finite points (N, 3) of the map cloud at ``path`` minus ``offset`` whose ``xy`` lies in the box
    ``[lo_xy, hi_xy]`` (in the offset coordinates) grown by ``margin_m``; InputError with fewer than
    ``min_points`` there (a map in another frame)."""
    xyz = read_cloud(path).xyz
    xyz = xyz - (np.zeros(3) if offset is None else np.asarray(offset, np.float64))
    lo = np.asarray(lo_xy, np.float64)[:2] - margin_m
    hi = np.asarray(hi_xy, np.float64)[:2] + margin_m
    near = xyz[np.all(np.isfinite(xyz), axis=1) & np.all((xyz[:, :2] >= lo) & (xyz[:, :2] <= hi), axis=1)]
    if len(near) < min_points:
        raise InputError(path, f"only {len(near)} map points within {margin_m:g} m of the cloud's footprint: is "
                               "the map in the same frame?")
    return near


def write_cloud(path: str | Path, cloud: Cloud) -> Path:
    """Write ``cloud`` atomically in the format of the extension (PLY/PCD binary, float64 coordinates)."""
    path = Path(path)
    writer = _WRITERS.get(path.suffix.lower())
    if writer is None:
        raise ValueError(f"unknown cloud extension {path.suffix!r}; expected one of {sorted(_WRITERS)}")
    return writer(path, cloud)
