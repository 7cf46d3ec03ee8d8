"""Multiresolution hash encoding (instant-ngp, Müller et al. 2022) in pure JAX.

Level ``l`` has resolution ``N_l = floor(N_min · b^l)`` with ``b = exp((ln N_max − ln N_min)/(L − 1))``.
A point ``x ∈ [0, 1]^3`` is scaled to ``x·N_l``; the 8 corners of its cell are looked up in the level's
table of ``T`` feature vectors (``F`` each) and blended trilinearly. Coarse levels with
``(N_l + 1)^3 ≤ T`` index the table one-to-one (``i + j·(N_l+1) + k·(N_l+1)^2``); finer levels hash
``(i·1 ⊕ j·2654435761 ⊕ k·805459861) mod T``. The table gather ``table[idx]`` is differentiated by
autodiff into a scatter-add, as in jaxngp. ``N_l`` may be passed as a (traced) array
(``encode(..., levels=spec.levels())`` with ``spec.shared()``: no ``N_max``, the dense flags kept): one compiled
encoder then serves every scene-scaled ``N_max`` with the same dense levels.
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
    dense: tuple[bool, ...] | None = None  # the dense flags of a spec without N_max (see shared())

    @property
    def table_size(self) -> int:
        return 2 ** self.log2_table

    @property
    def resolutions(self) -> tuple[int, ...]:
        """``N_l = floor(N_min · b^l)`` for each level."""
        if self.max_resolution <= 0:
            raise ValueError("this grid spec has no N_max (its levels are traced): pass encode(..., levels=...)")
        if self.n_levels == 1:
            return (self.base_resolution,)
        b = np.exp((np.log(self.max_resolution) - np.log(self.base_resolution)) / (self.n_levels - 1))
        return tuple(int(np.floor(self.base_resolution * b**level)) for level in range(self.n_levels))

    @property
    def dense_levels(self) -> tuple[bool, ...]:
        """Which levels fit one-to-one into the table (no hashing)."""
        if self.dense is not None:
            return self.dense
        return tuple((n + 1) ** 3 <= self.table_size for n in self.resolutions)

    @property
    def out_dim(self) -> int:
        return self.n_levels * self.n_features

    def levels(self) -> dict[str, np.ndarray]:
        """``N_l`` (L,) as a float32 array: :func:`encode`'s traced ``levels``."""
        return {"resolution": np.asarray(self.resolutions, np.float32)}

    def shared(self) -> HashGridSpec:
        """This spec without ``N_max`` (``max_resolution = 0``), keeping the dense flags: the static part, the
        same for the scenes of a preset (the flags only change where some ``N_l`` crosses ``T^{1/3} − 1``)."""
        return HashGridSpec(self.n_levels, self.n_features, self.log2_table, self.base_resolution, 0,
                            self.dense_levels)


def init_tables(key: jax.Array, spec: HashGridSpec, scale: float = 1e-4) -> jax.Array:
    """(L, T, F) tables drawn from U(−scale, scale) (instant-ngp's init)."""
    return jax.random.uniform(key, (spec.n_levels, spec.table_size, spec.n_features), jnp.float32, -scale, scale)


_OFFSETS = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], dtype=np.int32)  # (8, 3)


def _level_corners(pos: jax.Array, resolution: int | jax.Array, dense: bool, table_size: int
                   ) -> tuple[list[jax.Array], list[jax.Array]]:
    """The 8 corners' table indices and trilinear weights ``(B,)`` each, for points ``pos = x·N_l (B, 3)``;
    ``N_l`` is a number or a traced scalar (the same arithmetic either way).

    Index terms are separable per axis (``i·s_x + j·s_y + k·s_z``, or ``⊕`` of ``i·π_x`` … when hashed),
    so each corner costs one add/xor instead of three multiplies; ``mod T`` is ``& (T − 1)``."""
    base = jnp.clip(jnp.floor(pos), 0, resolution - 1)
    frac = pos - base
    b = base.astype(jnp.uint32)
    if not dense:
        mult = [np.uint32(m) for m in PRIMES]
    elif isinstance(resolution, int):
        mult = [np.uint32((resolution + 1) ** a) for a in range(3)]
    else:
        n1 = (resolution + 1).astype(jnp.uint32)
        mult = [np.uint32(1), n1, n1 * n1]
    terms = [(b[:, a] * mult[a], (b[:, a] + np.uint32(1)) * mult[a]) for a in range(3)]
    weights = [(1.0 - frac[:, a], frac[:, a]) for a in range(3)]
    idx, w = [], []
    for i, j, k in _OFFSETS:
        h = terms[0][i] + terms[1][j] + terms[2][k] if dense else (terms[0][i] ^ terms[1][j] ^ terms[2][k]) & \
            np.uint32(table_size - 1)
        idx.append(h.astype(jnp.int32))
        w.append(weights[0][i] * weights[1][j] * weights[2][k])
    return idx, w


def encode(tables: jax.Array, x: jax.Array, spec: HashGridSpec, level_weights: jax.Array | None = None,
           levels: dict[str, jax.Array] | None = None) -> jax.Array:
    """Features ``(..., L·F)`` of points ``x (..., 3)`` in the unit cube (clamped to it).

    ``level_weights (L,)`` scales level ``l``'s features by ``w_l`` (BARF-style coarse-to-fine during pose
    refinement, :func:`sapling_jax.coupling.schedule.c2f_level_weights`); None = all levels on.
    ``levels`` (:meth:`HashGridSpec.levels`, possibly traced) gives ``N_l`` as an array instead of the spec's
    constants (which then need no ``N_max``, :meth:`HashGridSpec.shared`): the same result, one program for all
    scenes with the same dense levels.

    ``f_l(x) = Σ_c w_c(x) θ_l[h_l(c)]`` over the 8 corners ``c``. On XLA:CPU the 8-term sum is written out
    as a fused multiply-add chain over the corner-major ``(8, B, F)`` gather: a reduction over the corner axis
    of ``(B, 8, F)`` compiles to a slow strided reduce (profiled: the forward pass 5-10x slower)."""
    batch_shape = x.shape[:-1]
    x = jnp.clip(x.reshape(-1, 3), 0.0, 1.0)
    feats = []
    for level, dense in enumerate(spec.dense_levels):
        res = spec.resolutions[level] if levels is None else levels["resolution"][level]
        idx, w = _level_corners(x * res, res, dense, spec.table_size)
        corners = tables[level][jnp.stack(idx)]  # (8, B, F): one gather (one scatter-add in the gradient)
        f = w[0][:, None] * corners[0]
        for c in range(1, 8):
            f = f + w[c][:, None] * corners[c]
        feats.append(f if level_weights is None else f * level_weights[level])
    return jnp.concatenate(feats, axis=-1).reshape(*batch_shape, spec.out_dim)
