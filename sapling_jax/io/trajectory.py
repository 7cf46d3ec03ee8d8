"""Trajectories: the :class:`Trajectory` container and its file formats (VILENS CSV, TUM, KITTI).

A trajectory is a time-ordered sequence of poses ``T_world_body`` (4×4 float64, maps body points
into the world/map frame) with int64 nanosecond stamps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..geometry import R_to_quat_xyzw, make_T, quat_xyzw_to_R
from .atomic import write_text
from .errors import InputError
from .stamps import ns_to_sec_nsec, ns_to_seconds_text, sec_nsec_to_ns, seconds_text_to_ns
from .text import data_lines, expect_columns, parse_float, parse_int, split_row


@dataclass
class Trajectory:
    """Poses ``T[i] = T_world_body(t_ns[i])``.

    Attributes:
        t_ns: (N,) int64 nanosecond timestamps, strictly increasing for a valid trajectory.
        T: (N, 4, 4) float64 homogeneous poses ``T_world_body``.
        ids: (N,) int64 pose ids (VILENS ``counter``; multi-session ids are ``1000·k + i``).
        frame: name of the world frame (e.g. ``"M1"``, ``"W"``), informative only.
    """

    t_ns: np.ndarray
    T: np.ndarray
    ids: np.ndarray | None = None
    frame: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64).reshape(-1)
        self.T = np.asarray(self.T, dtype=np.float64).reshape(-1, 4, 4)
        if self.ids is None:
            self.ids = np.arange(len(self.t_ns), dtype=np.int64)
        self.ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        if not (len(self.t_ns) == len(self.T) == len(self.ids)):
            raise ValueError(
                f"trajectory length mismatch: {len(self.t_ns)} stamps, {len(self.T)} poses, {len(self.ids)} ids"
            )

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) translations of ``T_world_body``."""
        return self.T[:, :3, 3]

    @property
    def t_s(self) -> np.ndarray:
        """Seconds relative to the first stamp (float64), for plotting only."""
        return (self.t_ns - self.t_ns[0]).astype(np.float64) * 1e-9 if len(self) else np.zeros(0)

    def subset(self, mask_or_index: np.ndarray) -> Trajectory:
        return Trajectory(self.t_ns[mask_or_index], self.T[mask_or_index], self.ids[mask_or_index], self.frame,
                          dict(self.meta))

    def transformed(self, T_new_world: np.ndarray, frame: str | None = None) -> Trajectory:
        """Left-multiply every pose: the same trajectory expressed in another world frame."""
        return Trajectory(self.t_ns.copy(), np.asarray(T_new_world, dtype=np.float64) @ self.T, self.ids.copy(),
                          self.frame if frame is None else frame, dict(self.meta))


# ---------------------------------------------------------------------------------------------------------
# File formats. Quaternion orders: VILENS CSV ``qx qy qz qw``, TUM ``qx qy qz qw``; KITTI stores the 3×4
# top of ``T_world_body`` row-major and has no stamps (``t_ns`` is the row index unless ``times`` is given).

FORMATS = ("vilens", "tum", "kitti")
VILENS_HEADER = "# counter, sec, nsec, x, y, z, qx, qy, qz, qw"
_QUAT_NORM_TOL = 1e-3


def session_pose_id(k: int, i) -> np.ndarray:
    """Multi-session pose id ``1000·k + i`` of pose ``i`` of session ``k`` (the lab's convention)."""
    i = np.asarray(i, dtype=np.int64)
    if np.any((i < 0) | (i >= 1000)):
        raise ValueError("per-session pose index must lie in [0, 1000)")
    return np.int64(1000) * int(k) + i


def split_pose_id(pose_id) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`session_pose_id`: ``(k, i)`` of ``1000·k + i``."""
    pose_id = np.asarray(pose_id, dtype=np.int64)
    return pose_id // 1000, pose_id % 1000


def _pose_from_xyz_quat(vals: list[float], path, lineno: int) -> np.ndarray:
    """4×4 from ``x y z qx qy qz qw``; the quaternion must be unit to 1e-3 (it is then normalised)."""
    q = np.asarray(vals[3:7], dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > _QUAT_NORM_TOL:
        raise InputError(path, f"quaternion norm {norm:.6g} is not 1", lineno)
    return make_T(quat_xyzw_to_R(q), np.asarray(vals[:3]))


def _check_increasing(t_ns: np.ndarray, linenos: list[int], path) -> None:
    bad = np.flatnonzero(np.diff(t_ns) <= 0)
    if len(bad):
        raise InputError(path, "timestamps are not strictly increasing", linenos[bad[0] + 1])


def read_vilens_csv(path: str | Path, frame: str = "") -> Trajectory:
    """VILENS ``slam_poses.csv``: ``counter, sec, nsec, x, y, z, qx, qy, qz, qw`` → ``T_map_base``.

    ``nsec`` is an integer column, so unpadded values (``5`` = 5 ns) are read as written.
    """
    ids, t_ns, T, linenos = [], [], [], []
    for lineno, line in data_lines(path):
        tok = split_row(line, ",")
        expect_columns(tok, 10, path, lineno)
        sec = parse_int(tok[1], path, lineno, "sec")
        nsec = parse_int(tok[2], path, lineno, "nsec")
        try:
            t_ns.append(sec_nsec_to_ns(sec, nsec))
        except ValueError as e:
            raise InputError(path, str(e), lineno) from None
        ids.append(parse_int(tok[0], path, lineno, "counter"))
        T.append(_pose_from_xyz_quat([parse_float(v, path, lineno) for v in tok[3:]], path, lineno))
        linenos.append(lineno)
    t = np.asarray(t_ns, dtype=np.int64)
    _check_increasing(t, linenos, path)
    return Trajectory(t, np.asarray(T).reshape(-1, 4, 4), np.asarray(ids, dtype=np.int64), frame,
                      {"source": str(path), "format": "vilens"})


def read_tum(path: str | Path, frame: str = "") -> Trajectory:
    """TUM ``timestamp x y z qx qy qz qw`` (seconds as decimal text, read exactly to the nanosecond)."""
    t_ns, T, linenos = [], [], []
    for lineno, line in data_lines(path):
        tok = split_row(line)
        expect_columns(tok, 8, path, lineno)
        try:
            t_ns.append(seconds_text_to_ns(tok[0]))
        except ValueError as e:
            raise InputError(path, f"timestamp: {e}", lineno) from None
        T.append(_pose_from_xyz_quat([parse_float(v, path, lineno) for v in tok[1:]], path, lineno))
        linenos.append(lineno)
    t = np.asarray(t_ns, dtype=np.int64)
    _check_increasing(t, linenos, path)
    return Trajectory(t, np.asarray(T).reshape(-1, 4, 4), None, frame, {"source": str(path), "format": "tum"})


def read_kitti(path: str | Path, frame: str = "", t_ns: np.ndarray | None = None) -> Trajectory:
    """KITTI rows of 12 values, the row-major 3×4 top of ``T_world_body``; rotations must be orthonormal.

    Without ``t_ns`` the stamps are the row indices (KITTI files carry none).
    """
    T = []
    for lineno, line in data_lines(path):
        tok = split_row(line)
        expect_columns(tok, 12, path, lineno)
        Ti = np.eye(4)
        Ti[:3, :4] = np.asarray([parse_float(v, path, lineno) for v in tok]).reshape(3, 4)
        err = float(np.abs(Ti[:3, :3] @ Ti[:3, :3].T - np.eye(3)).max())
        if err > 1e-3 or np.linalg.det(Ti[:3, :3]) < 0:
            raise InputError(path, f"rotation is not orthonormal (|RRᵀ - I| = {err:.3g})", lineno)
        T.append(Ti)
    if t_ns is None:
        t_ns = np.arange(len(T), dtype=np.int64)
    elif len(t_ns) != len(T):
        raise InputError(path, f"{len(T)} poses but {len(t_ns)} stamps given")
    return Trajectory(t_ns, np.asarray(T).reshape(-1, 4, 4), None, frame, {"source": str(path), "format": "kitti"})


def read_stamps(path: str | Path) -> np.ndarray:
    """One decimal-seconds stamp per row (KITTI ``times.txt``) → (N,) int64 ns, parsed exactly."""
    t_ns, linenos = [], []
    for lineno, line in data_lines(path):
        tok = split_row(line)
        expect_columns(tok, 1, path, lineno)
        try:
            t_ns.append(seconds_text_to_ns(tok[0]))
        except ValueError as e:
            raise InputError(path, f"timestamp: {e}", lineno) from None
        linenos.append(lineno)
    t = np.asarray(t_ns, dtype=np.int64)
    _check_increasing(t, linenos, path)
    return t


def infer_trajectory_format(path: str | Path) -> str:
    """``vilens`` (10 comma-separated columns), ``tum`` (8 columns) or ``kitti`` (12 columns)."""
    for lineno, line in data_lines(path):
        if "," in line:
            n = len(split_row(line, ","))
            if n == 10:
                return "vilens"
        else:
            n = len(line.split())
            if n == 8:
                return "tum"
            if n == 12:
                return "kitti"
        raise InputError(path, f"cannot tell the trajectory format from a row of {n} columns", lineno)
    raise InputError(path, "no poses in file")


def read_trajectory(path: str | Path, fmt: str | None = None, frame: str = "") -> Trajectory:
    """Read a VILENS CSV, TUM or KITTI trajectory; ``fmt=None`` infers it from the rows."""
    fmt = infer_trajectory_format(path) if fmt is None else fmt
    if fmt not in FORMATS:
        raise ValueError(f"unknown trajectory format {fmt!r}; expected one of {FORMATS}")
    return {"vilens": read_vilens_csv, "tum": read_tum, "kitti": read_kitti}[fmt](path, frame=frame)


def _rows_xyz_quat(traj: Trajectory) -> np.ndarray:
    q = R_to_quat_xyzw(traj.T[:, :3, :3]).reshape(-1, 4)
    return np.concatenate([traj.T[:, :3, 3], q], axis=1)


def write_trajectory(path: str | Path, traj: Trajectory, fmt: str) -> Path:
    """Write ``traj`` as ``fmt`` (atomically); floats are written with 17 significant digits (lossless)."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown trajectory format {fmt!r}; expected one of {FORMATS}")
    lines = []
    if fmt == "vilens":
        sec, nsec = ns_to_sec_nsec(traj.t_ns)
        lines.append(VILENS_HEADER)
        for i, s, n, row in zip(traj.ids, sec, nsec, _rows_xyz_quat(traj), strict=True):
            lines.append(f"{i}, {s}, {n}, " + ", ".join(f"{v:.17g}" for v in row))
    elif fmt == "tum":
        lines.append("# timestamp x y z qx qy qz qw")
        for t, row in zip(traj.t_ns, _rows_xyz_quat(traj), strict=True):
            lines.append(ns_to_seconds_text(t) + " " + " ".join(f"{v:.17g}" for v in row))
    else:
        for Ti in traj.T:
            lines.append(" ".join(f"{v:.17g}" for v in Ti[:3, :4].reshape(-1)))
    return write_text(path, "\n".join(lines) + "\n")
