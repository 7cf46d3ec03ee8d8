"""Rendering rays through the field: march → field on the compacted samples → composite.

``render_rays(model, field_params, origins, dirs, image_idx, grid, spec, key=None)`` is a pure function
(jit/grad-safe; ``origins``/``dirs`` may depend on learnable poses) returning colour, depth, accumulation,
packed weights and the per-ray completeness flag. ``render_image`` renders a whole camera in fixed-size
chunks on the host, re-rendering rays that did not fit the sample budget, so no ray is ever truncated.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .field import RadianceField, shared_field
from .occupancy import OccupancyGrid
from .rays import ray_box, rays_from_poses
from .render import (
    packed_composite,
    packed_median_depth,
    packed_normalised_median_depth,
    packed_quantile_depth,
    packed_weights,
    segment_starts,
)
from .sampling import march


@dataclass(frozen=True)
class RenderSpec:
    """Marching/rendering parameters; boxes as ``((min), (max))`` tuples in local coordinates.

    ``aabb`` bounds marching (the sapling box); ``grid_box`` is the cube the hash and occupancy grids
    cover. ``step = diag(aabb) / n_steps`` (``delta``, computed in float64 when not given). ``background`` is
    ``white``, ``black``, ``learned`` or ``random`` (a uniform colour per ray while training, instant-ngp;
    white at inference).

    A pytree: the boxes and ``delta`` are its leaves (traced under ``jit``, so saplings with other boxes run
    the same compiled program), ``n_steps``, ``budget``, ``background``, ``near_min`` and
    ``background_radius`` are static. Hashable too, for callers that pass it as a static argument.
    """

    aabb: tuple
    grid_box: tuple
    n_steps: int
    budget: int
    background: str = "white"
    near_min: float = 0.0
    background_radius: float = 0.0
    delta: float | None = None

    def __post_init__(self) -> None:
        if self.delta is None:
            lo, hi = np.asarray(self.aabb, np.float64)
            object.__setattr__(self, "delta", float(np.linalg.norm(hi - lo) / self.n_steps))

    @property
    def step(self) -> float:
        return self.delta

    def static(self) -> tuple:
        """The fields a compiled program depends on (the pytree's static part)."""
        return self.n_steps, self.budget, self.background, self.near_min, self.background_radius


def _spec_flatten(spec: RenderSpec):
    return (spec.aabb, spec.grid_box, spec.delta), spec.static()


def _spec_unflatten(static: tuple, leaves) -> RenderSpec:
    spec = object.__new__(RenderSpec)  # no __post_init__: the leaves may be tracers or placeholders
    for name, value in zip(("aabb", "grid_box", "delta", "n_steps", "budget", "background", "near_min",
                            "background_radius"), (*leaves, *static), strict=True):
        object.__setattr__(spec, name, value)
    return spec


jax.tree_util.register_pytree_node(RenderSpec, _spec_flatten, _spec_unflatten)


def background_point(origins: jax.Array, dirs: jax.Array, centre: jax.Array, radius: float) -> jax.Array:
    """Unit vectors ``u = (o + t d − c)/R`` to where the rays leave the sphere ``|x − c| = R`` (``t`` the larger
    root of ``t² + 2 b t + |o − c|² − R² = 0``, ``b = d·(o − c)``); origins outside it are clamped onto it."""
    oc = origins - centre
    b = jnp.sum(dirs * oc, axis=-1, keepdims=True)
    c = jnp.sum(oc * oc, axis=-1, keepdims=True) - radius**2
    t = -b + jnp.sqrt(jnp.maximum(b * b - jnp.minimum(c, 0.0), 0.0))
    x = oc + t * dirs
    return x / jnp.maximum(jnp.linalg.norm(x, axis=-1, keepdims=True), 1e-9)


def background_color(model: RadianceField, params, dirs: jax.Array, spec: RenderSpec,
                     origins: jax.Array | None = None) -> jax.Array:
    """The spec's background at inference; ``random`` (a training-time colour per ray) renders white."""
    if spec.background == "learned":
        u = dirs
        if spec.background_radius > 0 and origins is not None:
            centre = 0.5 * (jnp.asarray(spec.aabb[0], jnp.float32) + jnp.asarray(spec.aabb[1], jnp.float32))
            u = background_point(origins, dirs, centre, spec.background_radius)
        return model.apply(params, u, method=RadianceField.background)
    value = {"white": 1.0, "black": 0.0, "random": 1.0}[spec.background]
    return jnp.full(dirs.shape, value, jnp.float32)


def render_rays(model: RadianceField, field_params, origins: jax.Array, dirs: jax.Array, image_idx: jax.Array,
                grid: OccupancyGrid, spec: RenderSpec, key: jax.Array | None = None,
                background: jax.Array | None = None, active: jax.Array | None = None,
                jitter: jax.Array | None = None) -> dict[str, jax.Array]:
    """Render ``R`` rays: ``rgb (R, 3)``, ``depth (R,)`` (mean), ``depth_median (R,)``, ``acc (R,)``,
    ``ray_complete (R,)``, ``t_near``/``t_far (R,)`` (each ray's interval through the marching box, what the
    distortion loss normalises by; ``t_far = t_near`` for inactive rays), ``n_valid``, and the packed samples
    ``weights``/``t``/``tau``/``segment``/``first`` (B,) (``segment`` = ray, ``R`` on padding).

    ``background (R, 3)`` overrides the spec's background colour; rays with ``active (R,)`` False get no
    samples (a fixed ray-array shape serving a varying number of rays without recompiling); ``jitter (R, 1)``
    replaces the marching offsets drawn from ``key``."""
    r = origins.shape[0]
    aabb = jnp.asarray(spec.aabb, jnp.float32)
    near, far = ray_box(origins, dirs, aabb, spec.near_min)
    if active is not None:
        far = jnp.where(active, far, near)
    s = march(key, origins, dirs, near, far, grid, jnp.asarray(spec.grid_box, jnp.float32), spec.n_steps,
              spec.budget, spec.step, jitter)
    sigma, rgb = model.apply(field_params, s.x01, dirs[s.ray], image_idx[s.ray])
    tau = jnp.where(s.mask, sigma * spec.step, 0.0)
    first = segment_starts(s.ray, s.mask)
    weights = packed_weights(tau, first)
    segment = jnp.where(s.mask, s.ray, r)
    t = s.t.reshape(-1)[jnp.where(s.mask, s.flat, 0)]
    bg = background_color(model, field_params, dirs, spec, origins) if background is None else background
    color, depth, acc = packed_composite(weights, rgb, t, segment, r, bg)
    median = packed_median_depth(weights, tau, t, first, segment, r, spec.step)
    return {"rgb": color, "depth": depth, "depth_median": median, "acc": acc, "weights": weights, "t": t,
            "tau": tau, "segment": segment, "first": first, "ray_complete": s.ray_complete, "n_valid": s.n_valid,
            "t_near": near, "t_far": far}


@partial(jax.jit, static_argnames=("model", "spread", "normalised"))
def _render_chunk(model, params, R, t, d_cam, image_idx, grid, spec, spread=False, normalised=False):
    # model: a shared_field model (params carry the "scene" variables); spec: traced boxes. One program per
    # preset and chunk size, whatever the sapling.
    o, d = rays_from_poses(R, t, d_cam)
    out = render_rays(model, params, o, d, image_idx, grid, spec)
    res = {k: out[k] for k in ("rgb", "depth", "depth_median", "acc", "ray_complete")}
    if normalised:
        res["depth_median_normalised"] = packed_normalised_median_depth(
            out["weights"], out["tau"], out["t"], out["first"], out["segment"], o.shape[0], spec.step, out["acc"])
    if not spread:
        return res
    quartiles = [packed_quantile_depth(out["weights"], out["tau"], out["t"], out["first"], out["segment"],
                                       o.shape[0], spec.step, q) for q in (0.25, 0.75)]
    return {**res, "depth_spread": quartiles[1] - quartiles[0]}


def render_camera_rays(model: RadianceField, params, R: np.ndarray, t: np.ndarray, d_cam: np.ndarray,
                       grid: OccupancyGrid, spec: RenderSpec, chunk: int = 4096, image_idx: int = -1,
                       spread: bool = False, normalised: bool = False) -> dict[str, np.ndarray]:
    """Render the rays ``d_cam (P, 3)`` of one camera at pose ``(R, t)``: ``rgb (P, 3)``, ``depth``,
    ``depth_median``, ``acc``, and with ``spread`` also ``depth_spread`` (``t_¾ − t_¼``, the depth between a
    quarter and three quarters accumulated: a surface's thickness along the ray, large in fog; ``inf``/``nan``
    when ``A < ¾``; two more segmented scans per chunk, so only on request), and with ``normalised`` the depth
    ``depth_median_normalised`` where the accumulation reaches ``A/2`` (defined for semi-transparent rays too).

    Chunks of ``chunk`` rays; rays beyond the last complete one are carried to the next chunk. The chunks run
    one compiled program per preset and chunk size: the boxes are traced and the field's scene constants are
    moved into variables (:func:`~.field.shared_field`), so another sapling compiles nothing new."""
    p = len(d_cam)
    out = {"rgb": np.zeros((p, 3), np.float32), "depth": np.zeros(p, np.float32),
           "depth_median": np.zeros(p, np.float32), "acc": np.zeros(p, np.float32)}
    if spread:
        out["depth_spread"] = np.zeros(p, np.float32)
    if normalised:
        out["depth_median_normalised"] = np.zeros(p, np.float32)
    Rb = jnp.broadcast_to(jnp.asarray(R, jnp.float32), (chunk, 3, 3))
    tb = jnp.broadcast_to(jnp.asarray(t, jnp.float32), (chunk, 3))
    idx = jnp.full((chunk,), image_idx, jnp.int32)
    model, scene = shared_field(model)
    params = {**params, **scene}
    if spec.budget < spec.n_steps:
        raise ValueError(f"sample budget {spec.budget} < n_steps {spec.n_steps}: one ray may not fit")
    cursor = 0
    while cursor < p:
        n = min(chunk, p - cursor)
        d = np.zeros((chunk, 3), np.float32)
        d[:, 2] = 1.0
        d[:n] = d_cam[cursor:cursor + n]
        res = jax.device_get(_render_chunk(model, params, Rb, tb, jnp.asarray(d), idx, grid, spec, spread,
                                                   normalised))
        done = int(np.argmin(res["ray_complete"][:n])) if not res["ray_complete"][:n].all() else n
        for k in out:
            out[k][cursor:cursor + done] = res[k][:done]
        cursor += done
    return out
