"""LiDAR line-of-sight supervision (URF, Rematas et al. 2022; DS-NeRF): scans → rays → free-space/termination losses.

A return at range ``t_hit`` along the beam ``o + t d`` (``|d| = 1``) says the space in front of it is empty and,
when the return lies inside the box, that a surface is there. Along the beam's samples (weights ``w_i`` of the
same occupancy grid and quadrature as the camera rays, sample ``i`` covering ``[t_i − δ/2, t_i + δ/2]``):

- free space  ``L_free = Σ_{t_i + δ/2 ≤ t_hit − ε} w_i = 1 − T(t_hit − ε)`` → 0 (a return beyond the box: every
  in-box sample);
- termination ``L_term = 1 − Σ_{|t_i − t_hit| ≤ ε} w_i`` → 0, for returns inside the box only.

``ε = sqrt((k σ_r)² + c²)``: the return's range noise ``σ_r`` (``k`` sigmas) and the occupancy cell ``c``, which
quantises where the marcher finds density. Rays and the batch have static shapes: the rays are padded to a
power of two, ``n_lidar`` real ones are drawn from, a fixed ``batch`` per step, a fixed sample ``budget``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .losses import masked_mean
from .occupancy import OccupancyGrid
from .rays import ray_box
from .render import packed_weights, segment_starts
from .sampling import march


@dataclass
class LidarRays:
    """Beams in the NeRF's local frame: ``origins (N, 3)`` sensor positions, unit ``dirs (N, 3)``, return ranges
    ``t_hit (N,)`` (metres along ``dirs``), all float64."""

    origins: np.ndarray
    dirs: np.ndarray
    t_hit: np.ndarray

    def __len__(self) -> int:
        return len(self.t_hit)

    def subset(self, keep: np.ndarray) -> LidarRays:
        return LidarRays(self.origins[keep], self.dirs[keep], self.t_hit[keep])

    @property
    def returns(self) -> np.ndarray:
        """``(N, 3)`` return points ``o + t_hit d``."""
        return self.origins + self.t_hit[:, None] * self.dirs


def scan_rays(points_base: list[np.ndarray], T_frame_base: np.ndarray, T_base_lidar: np.ndarray,
              offset: np.ndarray | None = None) -> LidarRays:
    """Rays of scans ``points_base[s] (N_s, 3)`` (base frame) taken at poses ``T_frame_base (S, 4, 4)``, in local
    coordinates ``x − offset``: ``o = T_frame_base·t_base_lidar``, ``p = T_frame_base·p_base``, ``t_hit = |p − o|``,
    ``d = (p − o)/t_hit``. Returns at the sensor itself (``t_hit = 0``) carry no direction and are dropped."""
    offset = np.zeros(3) if offset is None else np.asarray(offset, np.float64)
    o_all, p_all = [], []
    for pts, T in zip(points_base, np.asarray(T_frame_base, np.float64).reshape(-1, 4, 4), strict=True):
        pts = np.asarray(pts, np.float64).reshape(-1, 3)
        o = T[:3, :3] @ T_base_lidar[:3, 3] + T[:3, 3] - offset
        o_all.append(np.broadcast_to(o, pts.shape))
        p_all.append(pts @ T[:3, :3].T + T[:3, 3] - offset)
    if not o_all:
        return LidarRays(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    o, p = np.concatenate(o_all), np.concatenate(p_all)
    t = np.linalg.norm(p - o, axis=1)
    keep = t > 1e-6
    return LidarRays(o[keep], (p - o)[keep] / t[keep, None], t[keep])


def box_segment(rays: LidarRays, aabb: np.ndarray, near_min: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``near, far`` (N,) of the beams in ``aabb`` (slab test, as the renderer's ``ray_box``)."""
    near, far = ray_box(jnp.asarray(rays.origins), jnp.asarray(rays.dirs), jnp.asarray(aabb), near_min)
    return np.asarray(near, np.float64), np.asarray(far, np.float64)


def rays_in_box(rays: LidarRays, aabb: np.ndarray, near_min: float = 0.0) -> LidarRays:
    """The beams that cross ``aabb`` before their return (``near < min(far, t_hit)``): only they say something
    about the box."""
    near, far = box_segment(rays, aabb, near_min)
    return rays.subset(near < np.minimum(far, rays.t_hit))


def epsilon(range_sigma: float, n_sigma: float, cell: float) -> float:
    """``ε = sqrt((k σ_r)² + c²)`` (metres)."""
    return float(np.hypot(n_sigma * range_sigma, cell))


def lidar_device_data(rays: LidarRays, eps: float, size: int) -> dict[str, jax.Array]:
    """The beams as float32 device arrays zero-padded to ``size`` rows (``n_lidar`` real ones; padded rows are
    never drawn), with ``ε`` as data (``lidar_eps``), so saplings of one preset share the compiled step."""
    n = len(rays)
    pad = size - n

    def padded(a: np.ndarray, fill: float) -> jax.Array:
        return jnp.asarray(np.concatenate([a, np.full((pad, *a.shape[1:]), fill)]), jnp.float32)

    return {"lidar_o": padded(rays.origins, 0.0), "lidar_d": padded(rays.dirs, 1.0 / np.sqrt(3.0)),
            "lidar_t": padded(rays.t_hit, 1.0), "n_lidar": jnp.int32(n), "lidar_eps": jnp.float32(eps)}


def line_of_sight(density_fn: Callable[[jax.Array], jax.Array], origins: jax.Array, dirs: jax.Array,
                  t_hit: jax.Array, eps: jax.Array, grid: OccupancyGrid, spec, budget: int,
                  key: jax.Array | None = None) -> dict[str, jax.Array]:
    """Per-beam ``free (R,)`` weight before ``t_hit − ε`` and ``near (R,)`` weight within ``±ε`` of the return,
    ``inside (R,)`` (the return lies in the marching box), ``complete (R,)`` (all of the beam's samples fitted
    ``budget``) and ``n_valid``; beams are marched (``spec``: boxes, step, ``n_steps``) through ``[near,
    min(far, t_hit + ε))`` of the occupancy ``grid`` and ``density_fn(x01) -> σ`` evaluated on the samples."""
    r = origins.shape[0]
    near, far = ray_box(origins, dirs, jnp.asarray(spec.aabb, jnp.float32), spec.near_min)
    inside = t_hit < far
    s = march(key, origins, dirs, near, jnp.minimum(far, t_hit + eps), grid,
              jnp.asarray(spec.grid_box, jnp.float32), spec.n_steps, budget, spec.step)
    sigma = density_fn(s.x01)
    tau = jnp.where(s.mask, sigma * spec.step, 0.0)
    w = packed_weights(tau, segment_starts(s.ray, s.mask))
    segment = jnp.where(s.mask, s.ray, r)
    t = s.t.reshape(-1)[jnp.where(s.mask, s.flat, 0)]
    th = jnp.concatenate([t_hit, jnp.zeros((1,), t_hit.dtype)])[segment]

    def per_ray(v):
        return jax.ops.segment_sum(v, segment, r + 1, indices_are_sorted=True)[:r]

    free = per_ray(jnp.where(t + 0.5 * spec.step <= th - eps, w, 0.0))
    close = per_ray(jnp.where(jnp.abs(t - th) <= eps, w, 0.0))
    return {"free": free, "near": close, "inside": inside & (near < far), "complete": s.ray_complete,
            "n_valid": s.n_valid}


def lidar_losses(density_fn: Callable[[jax.Array], jax.Array], data: dict, grid: OccupancyGrid, spec, batch: int,
                 budget: int, key: jax.Array) -> dict[str, jax.Array]:
    """``loss_lidar_free`` and ``loss_lidar_termination`` (means over the complete beams, the latter over those
    with the return in the box) of ``batch`` beams drawn from :func:`lidar_device_data`, and ``n_lidar_complete``."""
    k_idx, k_march = jax.random.split(key)
    idx = jax.random.randint(k_idx, (batch,), 0, data["n_lidar"])
    out = line_of_sight(density_fn, data["lidar_o"][idx], data["lidar_d"][idx], data["lidar_t"][idx],
                        data["lidar_eps"], grid, spec, budget, k_march)
    ok = out["complete"]
    return {"loss_lidar_free": masked_mean(out["free"], ok),
            "loss_lidar_termination": masked_mean(1.0 - out["near"], ok & out["inside"]),
            "n_lidar_complete": jnp.sum(ok)}


def lidar_depth_maps(rays: LidarRays, frames, aabb: np.ndarray) -> list[np.ndarray]:
    """Per-frame ``(H, W)`` ray-depth maps (``data.lidar_depth_map``, 0 = none) of the returns inside ``aabb``
    seen by ``frames`` (cameras at the training resolution): the ``nerf.loss.depth`` input from the same scans."""
    from .data import lidar_depth_map

    p = rays.returns
    p = p[np.all((p >= aabb[0]) & (p <= aabb[1]), axis=1)]
    return [lidar_depth_map(p, cam, T) for cam, T in zip(frames.cameras, frames.T_frame_cam, strict=True)]
