"""Data parallelism over the ray batch: the ``R`` rays of a step are split over the ``n`` visible devices.

A one-axis :class:`jax.sharding.Mesh` (``batch``) holds all devices; parameters, optimiser state,
occupancy grid and the training pixels are replicated (``NamedSharding(mesh, P())``). Inside the step,
:func:`render_sharded` runs :func:`~sapling_jax.nerf.renderer.render_rays` under ``jax.shard_map`` on
``R/n`` rays per device with ``B/n`` of the sample budget; per-ray outputs come back sharded over
``batch`` and the losses reduce over them as over one array, so the loss is the same mean over all rays
and ``shard_map``'s transpose all-reduces the parameter gradients. Marching offsets are drawn once for
the whole batch, so as long as no ray is cut by its device's budget the result equals one device's.
With one device there is no mesh and the step is the plain single-device program.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .field import RadianceField
from .occupancy import OccupancyGrid
from .renderer import RenderSpec, render_rays

AXIS = "batch"
_PER_RAY = ("rgb", "depth", "depth_median", "acc", "ray_complete", "t_near", "t_far")
_PER_SAMPLE = ("weights", "t", "tau", "segment", "first")


def batch_mesh(devices: list | None = None) -> Mesh | None:
    """A ``batch`` mesh over ``devices`` (all visible ones by default); None for a single device."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(devices, (AXIS,)) if len(devices) > 1 else None


def replicate(tree, mesh: Mesh | None):
    """``tree`` placed on every device of ``mesh`` (unchanged without a mesh)."""
    return tree if mesh is None else jax.device_put(tree, NamedSharding(mesh, P()))


def check_divisible(max_rays: int, budget: int, mesh: Mesh | None) -> None:
    """Each device needs a whole share of the ray arrays and of the sample budget."""
    n = 1 if mesh is None else mesh.size
    if max_rays % n or budget % n:
        raise ValueError(f"max_rays {max_rays} and sample budget {budget} must be multiples of the {n} devices")


def render_sharded(model: RadianceField, field_params, origins: jax.Array, dirs: jax.Array, image_idx: jax.Array,
                   grid: OccupancyGrid, spec: RenderSpec, mesh: Mesh | None, key: jax.Array | None = None,
                   background: jax.Array | None = None, active: jax.Array | None = None) -> dict[str, jax.Array]:
    """:func:`render_rays` of ``R`` rays split over ``mesh`` (``render_rays`` itself when ``mesh`` is None).

    Returns the same keys; ``segment`` indexes the global ray (``R`` on padding) and the packed per-sample
    arrays are the devices' ``B/n`` buffers one after the other (every ray's samples stay contiguous)."""
    r = origins.shape[0]
    jitter = None if key is None else jax.random.uniform(key, (r, 1))
    if mesh is None:
        return render_rays(model, field_params, origins, dirs, image_idx, grid, spec, background=background,
                           active=active, jitter=jitter)
    n = mesh.size
    check_divisible(r, spec.budget, mesh)
    local_spec = dataclasses.replace(spec, budget=spec.budget // n)
    r_local = r // n
    ray_args = {"origins": origins, "dirs": dirs, "image_idx": image_idx, "jitter": jitter,
                "background": background, "active": active}
    ray_args = {k: v for k, v in ray_args.items() if v is not None}

    def local(params, grid, rays):
        out = render_rays(model, params, rays["origins"], rays["dirs"], rays["image_idx"], grid, local_spec,
                          background=rays.get("background"), active=rays.get("active"), jitter=rays.get("jitter"))
        shard = jax.lax.axis_index(AXIS)
        out["segment"] = jnp.where(out["segment"] == r_local, r, out["segment"] + shard * r_local)
        out["n_valid"] = jax.lax.psum(out["n_valid"], AXIS)
        return {k: out[k] for k in (*_PER_RAY, *_PER_SAMPLE, "n_valid")}

    out_specs = {**{k: P(AXIS) for k in (*_PER_RAY, *_PER_SAMPLE)}, "n_valid": P()}
    fn = jax.shard_map(local, mesh=mesh, in_specs=(P(), P(), P(AXIS)), out_specs=out_specs)
    return fn(field_params, grid, ray_args)
