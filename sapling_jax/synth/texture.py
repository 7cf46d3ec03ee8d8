"""Procedural value noise (hashed integer lattice, smooth trilinear interpolation) and its fBm.

Used for terrain relief and albedo variation; pure functions of position and seed, so renders are
view-consistent (a texture is a property of the surface, not of the image).
"""

from __future__ import annotations

import numpy as np

_M1, _M2, _M3 = np.uint32(0x8DA6B343), np.uint32(0xD8163841), np.uint32(0xCB1AB31F)


def _hash(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """A uniform value in [0, 1) per integer lattice point (xor-shift-multiply integer hash)."""
    with np.errstate(over="ignore"):
        h = (ix.astype(np.uint32) * _M1) ^ (iy.astype(np.uint32) * _M2) ^ (iz.astype(np.uint32) * _M3)
        h ^= np.uint32(seed * 0x9E3779B1 & 0xFFFFFFFF)
        h ^= h >> np.uint32(15)
        h *= np.uint32(0x2C1B3C6D)
        h ^= h >> np.uint32(12)
        h *= np.uint32(0x297A2D39)
        h ^= h >> np.uint32(15)
    return h.astype(np.float64) / 4294967296.0


_CORNERS = np.array([[dx, dy, dz] for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)], np.int64)


def value_noise(p: np.ndarray, seed: int = 0) -> np.ndarray:
    """Smooth noise in [0, 1) at points ``p`` (..., 3), lattice spacing 1."""
    p = np.asarray(p, dtype=np.float64)
    i = np.floor(p)
    f = p - i
    w = f * f * (3.0 - 2.0 * f)
    corner = i.astype(np.int64)[None] + _CORNERS.reshape((8,) + (1,) * (p.ndim - 1) + (3,))
    h = _hash(corner[..., 0], corner[..., 1], corner[..., 2], seed)
    wc = np.where(_CORNERS.reshape((8,) + (1,) * (p.ndim - 1) + (3,)) == 1, w[None], 1.0 - w[None]).prod(-1)
    return (wc * h).sum(0)


def fbm(p: np.ndarray, octaves: int = 3, seed: int = 0) -> np.ndarray:
    """Fractal sum of :func:`value_noise` (gain 1/2, lacunarity 2), centred to [-0.5, 0.5)."""
    p = np.asarray(p, dtype=np.float64)
    total, amp, norm = np.zeros(p.shape[:-1]), 1.0, 0.0
    for o in range(octaves):
        total += amp * (value_noise(p * (2.0**o), seed + 101 * o) - 0.5)
        norm += amp
        amp *= 0.5
    return total / norm
