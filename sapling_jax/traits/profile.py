"""Vertical leaf profile: Gaussian KDE of leaf heights with boundary reflection, and voxel occupancy.

KDE over heights ``h_i`` above ground on ``[0, H]`` with bandwidth ``b`` and reflection at both ends:

    f(z) = 1/(n b) Σ_i [φ((z − h_i)/b) + φ((z + h_i)/b) + φ((z − 2H + h_i)/b)],   z ∈ [0, H]

so no mass leaks below the ground or above the top. Heights are first binned at ``b/20`` (binned KDE;
the relative error is ~(Δ/b)²/24 ≈ 1e-4), which makes 10⁶ points cost the same as 10³.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Profile:
    z_m: np.ndarray  # (G,) heights above ground where the KDE is sampled
    density: np.ndarray  # (G,) KDE, integrates to 1 over [0, H] (zeros when there are no points)
    bandwidth_m: float | None
    bandwidth_method: str
    layer_z_m: np.ndarray  # (V,) centres of the voxel layers
    occupied_m3: np.ndarray  # (V,) occupied voxel volume per layer
    voxel_m: float
    n_points: int


def silverman_bandwidth(h: np.ndarray) -> float:
    """Silverman's rule ``0.9 min(σ, IQR/1.34) n^{-1/5}`` (floored at 1 mm for degenerate samples)."""
    sigma = np.std(h)
    iqr = np.subtract(*np.percentile(h, [75, 25]))
    spread = min(sigma, iqr / 1.34) if iqr > 0 else sigma
    return float(max(0.9 * spread * len(h) ** -0.2, 1e-3))


def kde_reflected(h: np.ndarray, z: np.ndarray, bandwidth: float, top: float) -> np.ndarray:
    """Gaussian KDE of ``h`` at ``z`` reflected at 0 and ``top`` (binned at ``bandwidth/20``)."""
    h = np.clip(np.asarray(h, dtype=np.float64), 0.0, top)
    n_bins = max(int(np.ceil(top / (bandwidth / 20))), 1)
    counts, edges = np.histogram(h, bins=n_bins, range=(0.0, max(top, 1e-9)))
    centres = 0.5 * (edges[:-1] + edges[1:])
    used = counts > 0
    c, w = centres[used], counts[used].astype(np.float64)
    out = np.zeros(len(z))
    for mirror in (c, -c, 2 * top - c):
        u = (z[:, None] - mirror[None, :]) / bandwidth
        out += np.exp(-0.5 * u * u) @ w
    return out / (len(h) * bandwidth * np.sqrt(2 * np.pi))


def voxel_occupancy(xyz: np.ndarray, ground_z: float, top: float, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """Occupied voxel volume (m³) per horizontal layer of thickness ``voxel`` from the ground up."""
    n_layers = max(int(np.ceil(max(top, voxel) / voxel)), 1)
    layer_z = (np.arange(n_layers) + 0.5) * voxel
    if len(xyz) == 0:
        return layer_z, np.zeros(n_layers)
    keys = np.floor((xyz - [0.0, 0.0, ground_z]) / voxel).astype(np.int64)
    keys[:, 2] = np.clip(keys[:, 2], 0, n_layers - 1)
    occupied = np.unique(keys, axis=0)
    counts = np.bincount(occupied[:, 2], minlength=n_layers)
    return layer_z, counts * voxel**3


def vertical_profile(xyz: np.ndarray, ground_z: float, top: float, bandwidth_m: float | None = None,
                     n_samples: int = 200, voxel_m: float = 0.02) -> Profile:
    """Profile of the points ``xyz`` (usually the leaf points) between ``ground_z`` and ``ground_z + top``."""
    h = xyz[:, 2] - ground_z
    z = np.linspace(0.0, top, n_samples)
    layer_z, occ = voxel_occupancy(xyz, ground_z, top, voxel_m)
    if len(h) == 0 or top <= 0:
        return Profile(z, np.zeros(n_samples), None, "no points", layer_z, occ, voxel_m, len(h))
    if bandwidth_m is None:
        b, method = silverman_bandwidth(h), "Silverman's rule"
    else:
        b, method = float(bandwidth_m), "given"
    return Profile(z, kde_reflected(h, z, b, top), b, method, layer_z, occ, voxel_m, len(h))
