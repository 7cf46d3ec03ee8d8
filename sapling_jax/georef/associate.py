"""Associate SLAM poses ``T_M_base`` with GNSS fixes ``g`` by time.

Two rules: the paper's nearest timestamp within ``max_gap`` and (default) interpolation of the
trajectory to each fix time (SLERP + linear), which removes the up-to-half-period time error of
nearest matching at walking speed. An antenna lever arm ``l^base`` gives the antenna position
``x = T_M_base(t) · l``.
"""

from __future__ import annotations

import numpy as np

from sapling_jax.eval import associate_stamps
from sapling_jax.geometry import interpolate_poses
from sapling_jax.io.trajectory import Trajectory


def associate(traj: Trajectory, t_fix_ns: np.ndarray, method: str = "interpolate",
              max_gap_ns: int = 500_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Poses at the fixes.

    Returns:
        fix_idx: (K,) indices of the fixes that got a pose.
        T_M_base: (K, 4, 4) the pose for each of those fixes.

    ``"nearest"``: the pose with the nearest stamp, within ``max_gap_ns``. ``"interpolate"``: the
    trajectory interpolated to the fix time; fixes outside the trajectory or in a gap between poses
    longer than ``max_gap_ns`` are dropped.
    """
    t_fix_ns = np.asarray(t_fix_ns, np.int64)
    if method == "nearest":
        i_fix, i_pose = associate_stamps(t_fix_ns, traj.t_ns, max_gap_ns)
        i_fix, i_pose = np.asarray(i_fix, np.int64), np.asarray(i_pose, np.int64)
        return i_fix, traj.T[i_pose]
    if method == "interpolate":
        T_q, valid = interpolate_poses(traj.t_ns, traj.T, t_fix_ns, max_gap_ns=max_gap_ns)
        valid = np.asarray(valid, bool)
        return np.flatnonzero(valid), np.asarray(T_q)[valid]
    raise ValueError(f"unknown association method {method!r} (use 'interpolate' or 'nearest')")


def antenna_positions(T_M_base: np.ndarray, lever_arm_base: np.ndarray | None = None) -> np.ndarray:
    """(K, 3) antenna positions ``x = R · l + t`` in the map frame (``l = 0``: the base origin)."""
    T_M_base = np.asarray(T_M_base, np.float64).reshape(-1, 4, 4)
    if lever_arm_base is None:
        return T_M_base[:, :3, 3].copy()
    l = np.asarray(lever_arm_base, np.float64).reshape(3)
    return T_M_base[:, :3, :3] @ l + T_M_base[:, :3, 3]
