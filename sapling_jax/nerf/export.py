"""A trained field as a metric point cloud ``S_ij`` (in the map frame, offset added back).

- Density sampling: a voxel grid of ``voxel`` size inside the sapling box (optionally jittered),
  restricted to occupied cells, keeping points with opacity ``1 − exp(−σ·voxel) > opacity_threshold``;
  normals ``n = −∇σ / ‖∇σ‖``; colour ``c(x, −n)`` (the surface seen head-on, mean appearance).
- Depth back-projection: each pixel of the given views gives ``o + D·d`` where the accumulation
  ``A > acc_threshold`` (ns-export uses 0.5, SiLVR 0.98), coloured by the rendered colour; ``D`` is
  the median depth by default (the first surface, not a blend of a twig and the ground behind it).
- Statistical outlier removal (open3d): drop points whose mean distance to ``k`` neighbours exceeds
  the global mean by ``std_ratio`` standard deviations.
Coordinates are local (re-centred) until :func:`to_frame` adds ``offset`` (and optionally maps by
``T_E_frame`` into Earth coordinates).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from sapling_jax.io.cloud import Cloud
from sapling_jax.io.frames import Frames

from .field import RadianceField
from .occupancy import OccupancyGrid, lookup
from .rays import pixel_directions
from .renderer import render_camera_rays
from .scene import SceneSetup


@partial(jax.jit, static_argnames=("model",))
def _density_normal_color(model: RadianceField, params, x01: jax.Array, side: float):
    def sigma_sum(x):
        return jnp.sum(model.apply(params, x, method=RadianceField.density))

    sigma = model.apply(params, x01, method=RadianceField.density)
    grad = jax.grad(sigma_sum)(x01) / side  # ∂σ/∂x in world units
    n = -grad / jnp.maximum(jnp.linalg.norm(grad, axis=-1, keepdims=True), 1e-12)
    _, rgb = model.apply(params, x01, -n, jnp.full(x01.shape[0], -1, jnp.int32))
    return sigma, n, rgb


def density_cloud(model: RadianceField, params, grid: OccupancyGrid, scene: SceneSetup, voxel: float,
                  opacity_threshold: float = 0.5, jitter: bool = False, seed: int = 0, chunk: int = 65536
                  ) -> Cloud:
    """Points of the voxel grid in ``scene.aabb`` whose cell opacity exceeds the threshold (local coordinates)."""
    lo, hi = scene.aabb
    glo, ghi = scene.grid_box
    side = float(ghi[0] - glo[0])
    axes = [np.arange(lo[a] + voxel / 2, hi[a], voxel) for a in range(3)]
    rng = np.random.default_rng(seed)
    xs, ns, cs = [], [], []
    ny, nz = len(axes[1]), len(axes[2])
    yz = np.stack(np.meshgrid(axes[1], axes[2], indexing="ij"), -1).reshape(-1, 2)
    pending: list[np.ndarray] = []
    n_pending = 0

    def flush(pts: np.ndarray) -> None:
        for s in range(0, len(pts), chunk):
            p = pts[s:s + chunk]
            pad = np.zeros((chunk, 3), np.float32)
            pad[:len(p)] = (p - glo) / side
            sigma, n, rgb = jax.device_get(_density_normal_color(model, params, jnp.asarray(pad), side))
            keep = (1.0 - np.exp(-sigma[:len(p)] * voxel)) > opacity_threshold
            xs.append(p[keep])
            ns.append(n[:len(p)][keep])
            cs.append(rgb[:len(p)][keep])

    for x in axes[0]:
        pts = np.column_stack([np.full(ny * nz, x), yz])
        if jitter:
            pts = pts + rng.uniform(-voxel / 2, voxel / 2, pts.shape)
        occ = np.asarray(lookup(grid, jnp.asarray((pts - glo) / side, jnp.float32)))
        pending.append(pts[occ])
        n_pending += int(occ.sum())
        if n_pending >= chunk:
            flush(np.concatenate(pending))
            pending, n_pending = [], 0
    if pending:
        flush(np.concatenate(pending))
    xyz = np.concatenate(xs) if xs else np.zeros((0, 3))
    return Cloud(xyz, np.clip(np.concatenate(cs), 0, 1) if cs else None,
                 normals=np.concatenate(ns).astype(np.float64) if ns else None)


def depth_cloud(model: RadianceField, params, grid: OccupancyGrid, scene: SceneSetup, frames: Frames,
                acc_threshold: float = 0.98, stride: int = 1, chunk: int = 4096, median: bool = True) -> Cloud:
    """Back-projected depths of the views of ``frames`` (every ``stride``-th pixel), local coordinates:
    the median depth (first surface; needs ``A ≥ ½``) or, with ``median=False``, the expected depth."""
    xs, cs = [], []
    spec = scene.eval_render()
    lo, hi = scene.aabb
    for cam, T in zip(frames.cameras, frames.T_frame_cam, strict=True):
        d_cam = pixel_directions(cam).reshape(cam.height, cam.width, 3)[::stride, ::stride].reshape(-1, 3)
        out = render_camera_rays(model, params, T[:3, :3], T[:3, 3], d_cam, grid, spec, chunk)
        d = d_cam @ T[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        depth = out["depth_median"] if median else out["depth"]
        ok = (out["acc"] > acc_threshold) & np.isfinite(depth)
        p = T[:3, 3] + np.where(ok, depth, 0.0)[:, None] * d
        keep = ok & np.all((p >= lo) & (p <= hi), axis=1)
        xs.append(p[keep])
        cs.append(out["rgb"][keep])
    return Cloud(np.concatenate(xs), np.clip(np.concatenate(cs), 0, 1))


def remove_outliers(cloud: Cloud, k: int = 20, std_ratio: float = 2.0) -> Cloud:
    """open3d statistical outlier removal (keeps every attribute of the surviving points)."""
    if len(cloud) <= k:
        return cloud
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.xyz))
    _, idx = pcd.remove_statistical_outlier(nb_neighbors=k, std_ratio=std_ratio)
    return cloud.select(np.sort(np.asarray(idx, dtype=np.int64)))


def to_frame(cloud: Cloud, offset: np.ndarray, T_E_frame: np.ndarray | None = None) -> Cloud:
    """Local → frame coordinates (``x + offset``), then optionally → Earth by ``T_E_frame``."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(offset, np.float64)
    if T_E_frame is not None:
        T = np.asarray(T_E_frame, np.float64) @ T
    return cloud.transformed(T)
