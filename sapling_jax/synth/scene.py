"""A ray-castable scene: open3d's ``RaycastingScene`` over a :class:`~.mesh.TriMesh` and its face data."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from .mesh import TriMesh


@dataclass
class Hits:
    """Per ray: distance along the (unit) ray (inf on a miss), face index (-1 on a miss), unit face normal."""

    t: np.ndarray
    face: np.ndarray
    normal: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.face >= 0


class Scene:
    """Ray casting against ``mesh``; rays are (origin, unit direction) in the mesh's frame."""

    def __init__(self, mesh: TriMesh, no_shadow_instance: int | None = None):
        """``no_shadow_instance``: faces of this instance are visible but ignored by :meth:`occluded`."""
        self.mesh = mesh
        self._rc = self._build(mesh.vertices, mesh.triangles)
        self._shadow_rc = self._rc
        if no_shadow_instance is not None and np.any(mesh.instance == no_shadow_instance):
            self._shadow_rc = self._build(mesh.vertices, mesh.triangles[mesh.instance != no_shadow_instance])

    @staticmethod
    def _build(vertices: np.ndarray, triangles: np.ndarray) -> o3d.t.geometry.RaycastingScene:
        rc = o3d.t.geometry.RaycastingScene()
        if len(triangles):
            rc.add_triangles(
                o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(triangles.astype(np.uint32))
            )
        return rc

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        shape = dirs.shape[:-1]
        rays = (
            np.concatenate([np.broadcast_to(origins, dirs.shape), dirs], -1).reshape(-1, 6).astype(np.float32)
        )
        out = self._rc.cast_rays(o3d.core.Tensor(rays))
        t = out["t_hit"].numpy().astype(np.float64)
        face = out["primitive_ids"].numpy().astype(np.int64)
        face[~np.isfinite(t)] = -1
        face[face == np.iinfo(np.uint32).max] = -1
        normal = out["primitive_normals"].numpy().astype(np.float64)
        return Hits(t.reshape(shape), face.reshape(shape), normal.reshape(*shape, 3))

    def occluded(self, origins: np.ndarray, dirs: np.ndarray, t_max: float = np.inf) -> np.ndarray:
        """Whether each ray hits anything before ``t_max`` (shadow and sky-visibility rays)."""
        rays = np.concatenate([origins, dirs], -1).reshape(-1, 6).astype(np.float32)
        t = self._shadow_rc.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        return (t < t_max).reshape(origins.shape[:-1])
