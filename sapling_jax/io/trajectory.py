"""Trajectories: the :class:`Trajectory` container and its file formats (VILENS CSV, TUM, KITTI).

A trajectory is a time-ordered sequence of poses ``T_world_body`` (4×4 float64, maps body points
into the world/map frame) with int64 nanosecond stamps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
