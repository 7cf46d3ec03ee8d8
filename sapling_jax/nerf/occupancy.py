"""Occupancy grid over the (cubic) grid box: a ``G³`` density cache and its bitfield (instant-ngp).

Each cell holds the optical thickness of one marching step, ``σ(x)·δ``, at a jittered point of the cell.
An update decays every cell and refreshes a sample of cells: ``g ← max(0.95·g, g_new)`` (the max keeps
thin structures such as branches once seen), then ``occupied = g > min(τ_thr, mean(g))``. Half the
refreshed cells are drawn uniformly, half among the occupied ones. The update runs outside the jitted
train step on its own jitted function; it is a pure function of ``(grid, density_fn, key)``.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class OccupancyGrid:
    """``density (G, G, G)`` cached optical thickness and ``bitfield (G, G, G)`` bool occupancy."""

    density: jax.Array
    bitfield: jax.Array

    @property
    def resolution(self) -> int:
        return self.bitfield.shape[0]

    def fraction(self) -> jax.Array:
        return jnp.mean(self.bitfield.astype(jnp.float32))


def init_grid(resolution: int) -> OccupancyGrid:
    """All cells occupied until the first update."""
    g = (resolution,) * 3
    return OccupancyGrid(jnp.zeros(g, jnp.float32), jnp.ones(g, bool))


def lookup(grid: OccupancyGrid, x01: jax.Array) -> jax.Array:
    """Occupancy of points ``x01 (..., 3)`` in the unit cube (False outside)."""
    g = grid.resolution
    inside = jnp.all((x01 >= 0.0) & (x01 <= 1.0), axis=-1)
    ijk = jnp.clip((x01 * g).astype(jnp.int32), 0, g - 1)
    return inside & grid.bitfield[ijk[..., 0], ijk[..., 1], ijk[..., 2]]


def update_grid(grid: OccupancyGrid, density_fn: Callable[[jax.Array], jax.Array], key: jax.Array,
                n_cells: int, step_size01: float, decay: float = 0.95, threshold: float = 0.01,
                all_cells: bool = False) -> OccupancyGrid:
    """One instant-ngp update with ``n_cells`` refreshed cells (all cells when ``all_cells``).

    ``step_size01`` is the marching step in unit-cube coordinates, so ``density_fn(x)·δ`` is the
    optical thickness the marcher would see.
    """
    g = grid.resolution
    n_total = g**3
    k_uniform, k_occ, k_jitter = jax.random.split(key, 3)
    if all_cells:
        idx = jnp.arange(n_total)
    else:
        half = n_cells // 2
        uniform = jax.random.randint(k_uniform, (n_cells - half,), 0, n_total)
        occ = grid.bitfield.reshape(-1).astype(jnp.float32)
        p = jnp.where(jnp.sum(occ) > 0, occ, jnp.ones_like(occ))
        occupied = jax.random.choice(k_occ, n_total, (half,), p=p / jnp.sum(p))
        idx = jnp.concatenate([uniform, occupied])
    ijk = jnp.stack(jnp.unravel_index(idx, (g, g, g)), axis=-1).astype(jnp.float32)
    x01 = (ijk + jax.random.uniform(k_jitter, ijk.shape)) / g
    tau = density_fn(x01) * step_size01
    fresh = jnp.zeros(n_total, jnp.float32).at[idx].max(tau)
    density = jnp.maximum(decay * grid.density, fresh.reshape(g, g, g))
    thr = jnp.minimum(threshold, jnp.mean(density))
    return OccupancyGrid(density, density > thr)
