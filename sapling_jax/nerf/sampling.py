"""Ray marching with static shapes: ``S`` candidate steps per ray, a fixed budget of ``B`` samples.

Candidates sit at ``t_k = near + (k + u)·δ`` (``u ~ U(0,1)`` per ray, ``δ`` = box diagonal / S) for
``k < S``; a candidate is valid when ``t_k < far`` and its occupancy cell is set. The valid candidates are
compacted, in ray order, into the first slots of a ``B`` buffer (``jnp.nonzero(size=B)``) so the field
only runs on ``B`` points; results are scattered back to the ``(R, S)`` layout for compositing. A ray
whose valid samples did not all fit in the buffer is flagged ``~ray_complete`` (its loss is masked);
the trainer adapts ``R`` between steps so that ``B`` is just filled.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from .occupancy import OccupancyGrid, lookup


@struct.dataclass
class Samples:
    """Compacted samples: ``flat (B,)`` index into the ``(R, S)`` layout (``R·S`` = padding), ``ray (B,)``,
    ``x01 (B, 3)`` grid-box coordinates, ``mask (B,)`` real samples; ``t (R, S)`` candidate depths,
    ``delta`` step length, ``ray_complete (R,)``, ``n_valid`` candidates before truncation."""

    flat: jax.Array
    ray: jax.Array
    x01: jax.Array
    mask: jax.Array
    t: jax.Array
    delta: jax.Array
    ray_complete: jax.Array
    n_valid: jax.Array


def march(key: jax.Array | None, origins: jax.Array, dirs: jax.Array, near: jax.Array, far: jax.Array,
          grid: OccupancyGrid, grid_box: jax.Array, n_steps: int, budget: int, step: float,
          jitter: jax.Array | None = None) -> Samples:
    """Samples of rays ``(R, 3)`` inside ``[near, far)``; ``key=None`` puts them at cell centres (``u = ½``);
    ``jitter (R, 1)`` gives the offsets ``u`` directly (drawn once for a batch split across devices)."""
    r = origins.shape[0]
    if jitter is not None:
        u = jitter
    else:
        u = jnp.full((r, 1), 0.5) if key is None else jax.random.uniform(key, (r, 1))
    t = near[:, None] + (jnp.arange(n_steps)[None, :] + u) * step  # (R, S)
    x = origins[:, None, :] + t[..., None] * dirs[:, None, :]
    x01 = (x - grid_box[0]) / (grid_box[1] - grid_box[0])
    valid = (t < far[:, None]) & lookup(grid, x01)
    count = jnp.sum(valid, axis=-1)
    ray_complete = jnp.cumsum(count) <= budget
    (flat,) = jnp.nonzero(valid.reshape(-1), size=budget, fill_value=r * n_steps)
    mask = flat < r * n_steps
    safe = jnp.where(mask, flat, 0)
    ray = safe // n_steps
    return Samples(flat, ray, x01.reshape(-1, 3)[safe], mask, t, jnp.asarray(step, jnp.float32),
                   ray_complete, jnp.sum(count))


def scatter_to_rays(values: jax.Array, samples: Samples, n_rays: int, n_steps: int) -> jax.Array:
    """Compacted per-sample ``values (B, ...)`` back to ``(R, S, ...)``, zero where there was no sample."""
    tail = values.shape[1:]
    v = jnp.where(samples.mask.reshape(-1, *([1] * len(tail))), values, 0.0)
    out = jnp.zeros((n_rays * n_steps + 1, *tail), values.dtype).at[samples.flat].set(v)
    return out[:-1].reshape(n_rays, n_steps, *tail)
