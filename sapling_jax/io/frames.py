"""Posed image sets (what a NeRF is trained on): the :class:`Frames` container.

Poses are OpenCV ``T_frame_cam`` (camera → frame), expressed *re-centred*: the frame coordinates
of a point are ``p_local + offset``. Large coordinates (UTM) lose precision in float32 on the
device, so the offset is subtracted on the host and stored, never lost.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cameras import CameraModel


@dataclass
class Frames:
    """Images with cameras and poses.

    Attributes:
        image_paths: one path per frame.
        cameras: one :class:`CameraModel` per frame (may be the same object repeated).
        T_frame_cam: (N, 4, 4) float64 OpenCV camera-to-frame poses, re-centred by ``offset``.
        t_ns: (N,) int64 capture stamps (0 where unknown).
        offset: (3,) float64 added to local coordinates to get ``frame`` coordinates.
        frame: name of the frame the poses live in (``"M1"``, ``"W"``, ``"sfm"``, …).
        aabb: (2, 3) local-coordinate box ``[min, max]`` around the object (the sapling), or None.
        mask_paths: optional per-frame mask paths (non-zero = keep).
        epsg: EPSG code of the Earth frame when ``T_E_frame`` is given.
        T_E_frame: optional 4×4 from ``frame`` to Earth coordinates (Easting, Northing, Up).
        meta: anything else the writer should carry (source, sapling id, session, …).
    """

    image_paths: list[Path]
    cameras: list[CameraModel]
    T_frame_cam: np.ndarray
    t_ns: np.ndarray | None = None
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frame: str = ""
    aabb: np.ndarray | None = None
    mask_paths: list[Path] | None = None
    epsg: int | None = None
    T_E_frame: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.image_paths = [Path(p) for p in self.image_paths]
        self.T_frame_cam = np.asarray(self.T_frame_cam, dtype=np.float64).reshape(-1, 4, 4)
        n = len(self.image_paths)
        if len(self.cameras) != n or len(self.T_frame_cam) != n:
            raise ValueError(f"{n} images, {len(self.cameras)} cameras, {len(self.T_frame_cam)} poses")
        self.t_ns = np.zeros(n, np.int64) if self.t_ns is None else np.asarray(self.t_ns, np.int64).reshape(n)
        self.offset = np.asarray(self.offset, dtype=np.float64).reshape(3)
        if self.aabb is not None:
            self.aabb = np.asarray(self.aabb, dtype=np.float64).reshape(2, 3)

    def __len__(self) -> int:
        return len(self.image_paths)

    def with_poses(self, T_abs_cam: np.ndarray) -> Frames:
        """A copy with absolute poses ``T_abs_cam`` (N, 4, 4; the frame's coordinates before the offset)."""
        out = self.subset(np.arange(len(self)))
        T = np.asarray(T_abs_cam, np.float64).copy()
        T[:, :3, 3] -= out.offset
        out.T_frame_cam = T
        return out

    def subset(self, index) -> Frames:
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        return Frames(
            [self.image_paths[i] for i in index], [self.cameras[i] for i in index], self.T_frame_cam[index],
            self.t_ns[index], self.offset.copy(), self.frame, None if self.aabb is None else self.aabb.copy(),
            None if self.mask_paths is None else [self.mask_paths[i] for i in index], self.epsg,
            self.T_E_frame, dict(self.meta))
