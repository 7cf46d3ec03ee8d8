"""Keyframes of a session: poses ``T_Mk_base`` at the scan stamps, the scans, and local submaps.

A single scan of a narrow-FoV or sparse LiDAR is a weak place descriptor and a poor ICP target, so
each keyframe ``i`` also gets a submap: the scans ``i−n … i+n`` mapped into keyframe ``i``'s base
frame by the session's own odometry, ``p_i = T_Mk_i⁻¹ T_Mk_j p_j``, voxel-downsampled.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d

from sapling_jax.geometry import interpolate_poses, se3_inverse
from sapling_jax.georef.checks import check_trajectory
from sapling_jax.io.errors import InputError
from sapling_jax.io.trajectory import Trajectory


@dataclass
class SessionScans:
    """One session's keyframes.

    Attributes:
        name: session name (folder name).
        trajectory: keyframe poses ``T_Mk_base`` (stamps = scan stamps), in the session's map frame.
        load_scan: ``load_scan(i) -> (N, 3)`` points of keyframe ``i`` in its base frame.
        source: where the session came from (for error messages).
        full_trajectory: the session's full pose stream (for re-expressing every pose in ``M1``).
    """

    name: str
    trajectory: Trajectory
    load_scan: Callable[[int], np.ndarray]
    source: str | Path | None = None
    full_trajectory: Trajectory | None = None
    _cache: dict = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return len(self.trajectory)

    def scan(self, i: int) -> np.ndarray:
        if i not in self._cache:
            xyz = np.asarray(self.load_scan(i), np.float64).reshape(-1, 3)
            self._cache[i] = xyz[np.isfinite(xyz).all(axis=1)]
        return self._cache[i]

    def submap(self, i: int, n: int, voxel_m: float) -> np.ndarray:
        """Scans ``i−n … i+n`` in keyframe ``i``'s base frame, voxel-downsampled."""
        T_i_M = se3_inverse(self.trajectory.T[i])
        parts = []
        for j in range(max(0, i - n), min(len(self), i + n + 1)):
            T_ij = T_i_M @ self.trajectory.T[j]
            parts.append(self.scan(j) @ T_ij[:3, :3].T + T_ij[:3, 3])
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate(parts)))
        return np.asarray(pcd.voxel_down_sample(voxel_m).points)


def from_session(session, read_cloud: Callable[[Path], object], max_gap_s: float = 1.0) -> SessionScans:
    """Keyframes of an :class:`sapling_jax.io.Session`: its scans with poses interpolated to the scan stamps.

    Scans outside the trajectory (or in a pose gap over ``max_gap_s``) are dropped.

    Raises:
        InputError: the session has no scans, none overlaps the trajectory, or its poses are bad.
    """
    root = Path(session.root)
    traj = session.trajectory
    check_trajectory(traj, root / "slam_poses.csv", f"session {session.name} poses")
    t_scan = np.asarray(session.scan_t_ns, np.int64)
    if len(t_scan) == 0:
        raise InputError(root / "individual_clouds", f"session {session.name} has no scans")
    T, valid = interpolate_poses(traj.t_ns, traj.T, t_scan, max_gap_ns=int(max_gap_s * 1e9))
    keep = np.flatnonzero(valid)
    if len(keep) == 0:
        raise InputError(root / "individual_clouds", f"session {session.name}: none of its {len(t_scan)} scans "
                                                     f"lies within the pose stream in time")
    paths = [Path(session.scan_paths[i]) for i in keep]
    kf = Trajectory(t_scan[keep], T[keep], np.arange(len(keep)), traj.frame or session.name)
    return SessionScans(session.name, kf, lambda i: read_cloud(paths[i]).xyz, root, traj)
