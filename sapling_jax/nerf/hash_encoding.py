"""Multiresolution hash encoding (instant-ngp, Müller et al. 2022) in pure JAX.

Level ``l`` has resolution ``N_l = floor(N_min · b^l)`` with ``b = exp((ln N_max − ln N_min)/(L − 1))``.
A point ``x ∈ [0, 1]^3`` is scaled to ``x·N_l``; the 8 corners of its cell are looked up in the level's
table of ``T`` feature vectors (``F`` each) and blended trilinearly. Coarse levels with
``(N_l + 1)^3 ≤ T`` index the table one-to-one (``i + j·(N_l+1) + k·(N_l+1)^2``); finer levels hash
``(i·1 ⊕ j·2654435761 ⊕ k·805459861) mod T``. The table gather ``table[idx]`` is differentiated by
autodiff into a scatter-add, as in jaxngp.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

PRIMES = (1, 2654435761, 805459861)


@dataclass(frozen=True)
class HashGridSpec:
    """Static shape of a hash grid: ``n_levels`` L, ``n_features`` F, ``log2_table`` log2 T, N_min, N_max."""

    n_levels: int = 16
    n_features: int = 2
    log2_table: int = 19
    base_resolution: int = 16
    max_resolution: int = 2048

    @property
    def table_size(self) -> int:
        return 2 ** self.log2_table

    @property
    def resolutions(self) -> tuple[int, ...]:
        """``N_l = floor(N_min · b^l)`` for each level."""
        if self.n_levels == 1:
            return (self.base_resolution,)
        b = np.exp((np.log(self.max_resolution) - np.log(self.base_resolution)) / (self.n_levels - 1))
        return tuple(int(np.floor(self.base_resolution * b**level)) for level in range(self.n_levels))

    @property
    def dense_levels(self) -> tuple[bool, ...]:
        """Which levels fit one-to-one into the table (no hashing)."""
        return tuple((n + 1) ** 3 <= self.table_size for n in self.resolutions)

    @property
    def out_dim(self) -> int:
        return self.n_levels * self.n_features


def init_tables(key: jax.Array, spec: HashGridSpec, scale: float = 1e-4) -> jax.Array:
    """(L, T, F) tables drawn from U(−scale, scale) (instant-ngp's init)."""
    return jax.random.uniform(key, (spec.n_levels, spec.table_size, spec.n_features), jnp.float32, -scale, scale)


def corner_indices(corners: jax.Array, resolution: int, dense: bool, table_size: int) -> jax.Array:
    """Table index of integer grid corners ``(..., 3)`` of one level (one-to-one or hashed)."""
    c = corners.astype(jnp.uint32)
    if dense:
        n = np.uint32(resolution + 1)
        return (c[..., 0] + c[..., 1] * n + c[..., 2] * n * n).astype(jnp.int32)
    h = (c[..., 0] * np.uint32(PRIMES[0])) ^ (c[..., 1] * np.uint32(PRIMES[1])) ^ (c[..., 2] * np.uint32(PRIMES[2]))
    return (h % np.uint32(table_size)).astype(jnp.int32)


_OFFSETS = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], dtype=np.int32)  # (8, 3)


def encode(tables: jax.Array, x: jax.Array, spec: HashGridSpec, level_weights: jax.Array | None = None) -> jax.Array:
    """Features ``(..., L·F)`` of points ``x (..., 3)`` in the unit cube (clamped to it).

    ``level_weights (L,)`` scales level ``l``'s features by ``w_l`` (BARF-style coarse-to-fine during pose
    refinement, :func:`sapling_jax.coupling.schedule.c2f_level_weights`); None = all levels on."""
    batch_shape = x.shape[:-1]
    x = jnp.clip(x.reshape(-1, 3), 0.0, 1.0)
    feats = []
    for level, (res, dense) in enumerate(zip(spec.resolutions, spec.dense_levels, strict=True)):
        pos = x * res
        base = jnp.clip(jnp.floor(pos), 0, res - 1)
        frac = pos - base  # in [0, 1] (== 1 only on the upper face)
        corners = base.astype(jnp.int32)[:, None, :] + _OFFSETS[None]  # (B, 8, 3)
        idx = corner_indices(corners, res, dense, spec.table_size)  # (B, 8)
        w = jnp.prod(jnp.where(_OFFSETS[None] == 1, frac[:, None, :], 1.0 - frac[:, None, :]), axis=-1)  # (B, 8)
        f = tables[level][idx]  # (B, 8, F)
        feats.append(jnp.sum(w[..., None] * f, axis=1))
        if level_weights is not None:
            feats[-1] = feats[-1] * level_weights[level]
    return jnp.concatenate(feats, axis=-1).reshape(*batch_shape, spec.out_dim)
