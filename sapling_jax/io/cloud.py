"""Point clouds: the :class:`Cloud` container and its formats (PLY, PCD, XYZ, LAS/LAZ; E57 read only)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Cloud:
    """A point cloud with optional per-point attributes.

    Attributes:
        xyz: (N, 3) float64 positions (metres; UTM-sized coordinates are fine in float64).
        rgb: (N, 3) float32 colours in [0, 1], or None.
        labels: (N,) int32 per-point class labels, or None (synthetic convention: 0 wood, 1 leaf,
            2 ground, 3 other).
        normals: (N, 3) float64 unit normals, or None.
        fields: further named per-point scalar fields, each (N,) array (intensity, time, ring, …).
        viewpoint: optional 4×4 sensor pose (PCD ``VIEWPOINT``: the cloud is in the sensor frame and
            ``viewpoint`` maps it into the world).
    """

    xyz: np.ndarray
    rgb: np.ndarray | None = None
    labels: np.ndarray | None = None
    normals: np.ndarray | None = None
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    viewpoint: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.xyz = np.asarray(self.xyz, dtype=np.float64).reshape(-1, 3)
        n = len(self.xyz)
        if self.rgb is not None:
            self.rgb = np.asarray(self.rgb, dtype=np.float32).reshape(n, 3)
        if self.labels is not None:
            self.labels = np.asarray(self.labels, dtype=np.int32).reshape(n)
        if self.normals is not None:
            self.normals = np.asarray(self.normals, dtype=np.float64).reshape(n, 3)
        for k, v in self.fields.items():
            v = np.asarray(v)
            if v.shape[0] != n:
                raise ValueError(f"field {k!r} has {v.shape[0]} values for {n} points")
            self.fields[k] = v

    def __len__(self) -> int:
        return len(self.xyz)

    def select(self, mask_or_index: np.ndarray) -> Cloud:
        """The sub-cloud at a boolean mask or index array, all attributes kept."""
        def pick(a):
            return None if a is None else a[mask_or_index]
        return Cloud(self.xyz[mask_or_index], pick(self.rgb), pick(self.labels), pick(self.normals),
                     {k: v[mask_or_index] for k, v in self.fields.items()}, self.viewpoint)

    def transformed(self, T: np.ndarray) -> Cloud:
        """Points (and normals) mapped by the 4×4 transform ``T``."""
        T = np.asarray(T, dtype=np.float64)
        xyz = self.xyz @ T[:3, :3].T + T[:3, 3]
        normals = None if self.normals is None else self.normals @ T[:3, :3].T
        return Cloud(xyz, self.rgb, self.labels, normals, dict(self.fields), None)
