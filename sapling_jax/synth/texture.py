"""Procedural value noise (Perlin-style permutation-table lattice, smooth trilinear interpolation) and fBm.

Used for terrain relief and albedo variation; pure functions of position and seed, so renders are
view-consistent (a texture is a property of the surface, not of the image). The lattice value at
integer point ``(i, j, k)`` is ``V[P[P[P[i] + j] + k]]`` with a seeded permutation ``P`` of 0..255
(period 256 lattice cells).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=64)
def _tables(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng([7919, seed])
    perm = rng.permutation(256).astype(np.int32)
    return np.concatenate([perm, perm]), rng.random(256)


def value_noise(p: np.ndarray, seed: int = 0) -> np.ndarray:
    """Smooth noise in [0, 1) at points ``p`` (..., 3), lattice spacing 1."""
    p = np.asarray(p, dtype=np.float64)
    perm, val = _tables(int(seed))
    i = np.floor(p)
    f = p - i
    w = f * f * (3.0 - 2.0 * f)
    i = i.astype(np.int64) & 255
    ix, iy, iz = i[..., 0], i[..., 1], i[..., 2]
    a, b = perm[ix], perm[ix + 1]
    aa, ab, ba, bb = perm[a + iy], perm[a + iy + 1], perm[b + iy], perm[b + iy + 1]
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]

    def lerp(u, v, t):
        return u + t * (v - u)

    def corner(row):
        return lerp(val[perm[row + iz]], val[perm[row + iz + 1]], wz)

    return lerp(lerp(corner(aa), corner(ab), wy), lerp(corner(ba), corner(bb), wy), wx)


def fbm(p: np.ndarray, octaves: int = 3, seed: int = 0) -> np.ndarray:
    """Fractal sum of :func:`value_noise` (gain 1/2, lacunarity 2), centred to [-0.5, 0.5)."""
    p = np.asarray(p, dtype=np.float64)
    total, amp, norm = np.zeros(p.shape[:-1]), 1.0, 0.0
    for o in range(octaves):
        total += amp * (value_noise(p * (2.0**o), seed + 101 * o) - 0.5)
        norm += amp
        amp *= 0.5
    return total / norm
