"""Pose graphs: the :class:`PoseGraph` container (VILENS ``slam_pose_graph.g2o`` reader/writer here).

Information matrices are stored in **(t, R)** order (6×6, translation first) as in VILENS g2o
``EDGE_SE3:QUAT``; open3d and GTSAM use (R, t) — convert with :func:`info_tR_to_Rt`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class PoseGraphEdge:
    """Relative pose ``T_ij = T_i^{-1} T_j`` from vertex ``i`` to vertex ``j`` with 6×6 (t, R) information."""

    i: int
    j: int
    T_ij: np.ndarray
    info_tR: np.ndarray = field(default_factory=lambda: np.eye(6))
    kind: str = "odometry"  # "odometry" | "loop"


@dataclass
class PoseGraph:
    """Vertices ``T_world_vertex`` keyed by id (with stamps) and relative-pose edges.

    ``gnss_lla_ref`` holds the VILENS ``GNSS_LLA_REF`` (lat, lon, alt), ``T_gnss_map`` the
    ``GNSS_LLA_TO_MAP`` transform when present, ``platform_id`` the ``PLATFORM_ID`` tag.
    """

    ids: np.ndarray
    t_ns: np.ndarray
    T: np.ndarray
    edges: list[PoseGraphEdge] = field(default_factory=list)
    gnss_lla_ref: np.ndarray | None = None
    T_gnss_map: np.ndarray | None = None
    platform_id: int | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64).reshape(-1)
        self.T = np.asarray(self.T, dtype=np.float64).reshape(-1, 4, 4)


def info_tR_to_Rt(info_tR: np.ndarray) -> np.ndarray:
    """Permute a 6×6 information matrix from (t, R) to (R, t) order (open3d / GTSAM)."""
    p = np.r_[3:6, 0:3]
    return np.asarray(info_tR)[np.ix_(p, p)]


def info_Rt_to_tR(info_Rt: np.ndarray) -> np.ndarray:
    """Inverse of :func:`info_tR_to_Rt` (the permutation is its own inverse)."""
    return info_tR_to_Rt(info_Rt)
