"""A session's LiDAR scans in a time window: ``individual_clouds/cloud_<sec>_<nsec:09d>.pcd`` (base frame) and the
sensor's mounting ``T_base_lidar`` (``calibration.yaml`` ``meta.T_base_lidar``)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .calibration import check_rigid, read_calibration
from .cloud_files import read_cloud
from .errors import InputError
from .session import stamped_files

log = logging.getLogger("sapling_jax.io")


@dataclass
class ScanWindow:
    """Scans stamped ``t_ns (S,)`` int64 with their points ``points_base[s] (N_s, 3)`` in the base frame, and
    ``T_base_lidar`` (4×4): the sensor origin of every beam is ``T_base_lidar[:3, 3]``."""

    t_ns: np.ndarray
    points_base: list[np.ndarray]
    T_base_lidar: np.ndarray
    paths: list[Path]


def read_T_base_lidar(session_root: str | Path) -> np.ndarray:
    """``meta.T_base_lidar`` of the session's ``calibration.yaml``; identity (sensor at the base origin, as
    VILENS writes its clouds) when there is no calibration or it does not name one."""
    path = Path(session_root) / "calibration.yaml"
    if not path.is_file():
        log.warning("%s: no calibration.yaml, LiDAR taken at the base origin", session_root)
        return np.eye(4)
    value = read_calibration(path).meta.get("T_base_lidar")
    if value is None:
        log.warning("%s: no meta.T_base_lidar, LiDAR taken at the base origin", path)
        return np.eye(4)
    try:
        T = np.asarray(value, np.float64).reshape(4, 4)
    except (TypeError, ValueError):
        raise InputError(path, "meta.T_base_lidar is not a 4×4 matrix") from None
    check_rigid(path, "meta.T_base_lidar", T)
    return T


def read_scans(session_root: str | Path, t_start_ns: int, t_end_ns: int) -> ScanWindow:
    """The scans of ``session_root`` stamped in ``[t_start_ns, t_end_ns]`` (possibly none)."""
    root = Path(session_root)
    clouds = root / "individual_clouds"
    if not clouds.is_dir():
        raise InputError(clouds, "session has no individual_clouds/ folder (LiDAR scans)")
    t_ns, paths = stamped_files(sorted(clouds.glob("*.pcd")))
    keep = (t_ns >= int(t_start_ns)) & (t_ns <= int(t_end_ns))
    paths = [p for p, k in zip(paths, keep, strict=True) if k]
    points = [np.asarray(read_cloud(p).xyz, np.float64) for p in paths]
    return ScanWindow(t_ns[keep], points, read_T_base_lidar(root), paths)
