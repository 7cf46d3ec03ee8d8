"""SLAM camera poses at image stamps: ``T_M_cam(t) = T_M_base(t) · T_base_cam``.

``T_M_base(t)`` is interpolated between the bracketing SLAM poses (SLERP + linear). An image has
no SLAM pose when it lies outside the trajectory or its bracketing poses are more than
``max_gap_ns`` apart (a gap in the SLAM output, not something to bridge by interpolation).
"""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry import interpolate_poses
from sapling_jax.io.trajectory import Trajectory


def slam_camera_poses(
    trajectory: Trajectory, T_base_cam: np.ndarray, t_ns: np.ndarray, max_gap_ns: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 4) ``T_M_cam`` at ``t_ns`` (N,) and the (N,) validity mask (NaN poses where invalid).

    ``T_base_cam`` is one 4×4 extrinsic or one per image (N, 4, 4) for a multi-camera rig.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    T_base_cam = np.broadcast_to(np.asarray(T_base_cam, dtype=np.float64), (len(t_ns), 4, 4))
    if len(trajectory) == 0:
        return np.full((len(t_ns), 4, 4), np.nan), np.zeros(len(t_ns), bool)
    T_M_base, valid = interpolate_poses(trajectory.t_ns, trajectory.T, t_ns, max_gap_ns=max_gap_ns)
    T_M_cam = np.asarray(T_M_base, dtype=np.float64) @ T_base_cam
    valid = np.asarray(valid, bool)
    T_M_cam[~valid] = np.nan
    return T_M_cam, valid
