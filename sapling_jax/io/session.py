"""One recording session in the lab layout → :class:`Session`.

::

    sessions/<id>/slam_poses.csv                                  # T_M_base, VILENS CSV (required)
    sessions/<id>/slam_pose_graph.g2o                             # optional
    sessions/<id>/individual_clouds/cloud_<sec>_<nsec:09d>.pcd    # scans in the base frame
    sessions/<id>/gnss.csv | *.nmea                               # optional
    sessions/<id>/images/cam<k>/<sec>.<nsec:09d>.jpg              # optional
    sessions/<id>/calibration.yaml                                # optional
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .calibration import read_calibration
from .cameras import RigCalibration
from .errors import InputError
from .g2o import read_pose_graph
from .gnss import GnssFixes
from .gnss_files import read_gnss
from .images import image_name_to_ns
from .pose_graph import PoseGraph
from .stamps import ns_to_sec_nsec
from .trajectory import Trajectory, read_vilens_csv

_SCAN = re.compile(r"^cloud_(\d+)_(\d{9})\.pcd$")
IMAGE_EXTS = (".jpg", ".jpeg", ".png")


@dataclass
class Session:
    """A session's files, read: poses ``T_M_base`` in the session's own map frame ``M_<name>``.

    ``images[cam] = (t_ns (K,) int64, paths)`` sorted by time; ``scan_t_ns``/``scan_paths`` likewise.
    """

    name: str
    root: Path
    trajectory: Trajectory
    scan_t_ns: np.ndarray
    scan_paths: list[Path]
    gnss: GnssFixes | None = None
    calibration: RigCalibration | None = None
    images: dict[str, tuple[np.ndarray, list[Path]]] = field(default_factory=dict)
    pose_graph: PoseGraph | None = None


def scan_file_name(t_ns: int) -> str:
    """``cloud_<sec>_<nsec:09d>.pcd`` for a scan stamp."""
    sec, nsec = ns_to_sec_nsec(t_ns)
    return f"cloud_{int(sec)}_{int(nsec):09d}.pcd"


def scan_name_to_ns(name: str | Path) -> int:
    m = _SCAN.match(Path(name).name)
    if not m:
        raise InputError(name, "scan file name is not cloud_<sec>_<nsec:09d>.pcd")
    return int(m.group(1)) * 1_000_000_000 + int(m.group(2))


def stamped_files(paths: list[Path]) -> tuple[np.ndarray, list[Path]]:
    """Scan (``.pcd``) or image files sorted by the stamp in their names; two files with one stamp are an error."""
    pairs = sorted((scan_name_to_ns(p) if p.suffix == ".pcd" else image_name_to_ns(p), p) for p in paths)
    t = np.asarray([t for t, _ in pairs], np.int64)
    dup = np.flatnonzero(np.diff(t) == 0)
    if len(dup):
        raise InputError(pairs[dup[0] + 1][1], f"two files share the stamp {t[dup[0]]} ns")
    return t, [p for _, p in pairs]


def read_session(root: str | Path) -> Session:
    """Read every file of a session folder (optional ones are None or empty when absent)."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "session folder not found")
    name = root.name
    traj = read_vilens_csv(root / "slam_poses.csv", frame=f"M_{name}")
    clouds = root / "individual_clouds"
    scan_t, scan_paths = stamped_files(sorted(clouds.glob("*.pcd"))) if clouds.is_dir() else (np.zeros(0, np.int64), [])
    gnss_files = [root / "gnss.csv"] if (root / "gnss.csv").is_file() else sorted(root.glob("*.nmea"))
    gnss = read_gnss(gnss_files[0]) if gnss_files else None
    calib = read_calibration(root / "calibration.yaml") if (root / "calibration.yaml").is_file() else None
    images = {}
    if (root / "images").is_dir():
        for cam_dir in sorted(d for d in (root / "images").iterdir() if d.is_dir()):
            files = [p for p in cam_dir.iterdir() if p.suffix.lower() in IMAGE_EXTS]
            if files:
                images[cam_dir.name] = stamped_files(files)
    graph_path = root / "slam_pose_graph.g2o"
    graph = read_pose_graph(graph_path) if graph_path.is_file() else None
    return Session(name, root, traj, scan_t, scan_paths, gnss, calib, images, graph)
