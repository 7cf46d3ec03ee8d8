"""Stem height: the highest point above a local ground estimate, robust to isolated outliers.

Outliers (NeRF floaters, stray returns) are points in small clusters: the graph joining points closer
than ``r = k_r · median nearest-neighbour spacing`` is split into connected components and components
of fewer than ``min_cluster`` points are dropped. ``k_r`` is large (10) because sparsely sampled leaves
and twig tips sit several spacings from the rest of the sapling. Height is then ``max z − z_ground`` over the rest, with
``z_ground`` given (plot map) or the lowest remaining point (the cloud's base). A percentile would
bias the height low (−1.7 cm at the 99th percentile on a 1 m sapling), so none is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


@dataclass
class Height:
    height_m: float
    top_z: float
    ground_z: float
    method: str
    inliers: np.ndarray  # (N,) bool, points kept by the outlier filter


def median_spacing(xyz: np.ndarray, sample: int = 20_000, seed: int = 0) -> float:
    """Median distance from a point to its nearest neighbour (on a random subset for big clouds)."""
    idx = np.random.default_rng(seed).choice(len(xyz), min(sample, len(xyz)), replace=False)
    d, _ = cKDTree(xyz).query(xyz[idx], k=2)
    return float(np.median(d[:, 1]))


def cluster_inliers(xyz: np.ndarray, radius: float, min_cluster: int, k: int = 10) -> np.ndarray:
    """Mask of points whose component has at least ``min_cluster`` points, in the graph joining each
    point to its ``k`` nearest neighbours closer than ``radius`` (memory O(N k), unlike all pairs)."""
    n = len(xyz)
    k = min(k + 1, n)
    d, j = cKDTree(xyz).query(xyz, k=k, distance_upper_bound=radius, workers=-1)
    ok = np.isfinite(d[:, 1:])
    rows = np.broadcast_to(np.arange(n)[:, None], ok.shape)[ok]
    g = coo_matrix((np.ones(len(rows)), (rows, j[:, 1:][ok])), shape=(n, n))
    _, label = connected_components(g, directed=False)
    size = np.bincount(label)
    return size[label] >= min_cluster


def stem_height(xyz: np.ndarray, ground_z: float | None = None, spacing_factor: float = 10.0,
                min_cluster: int = 10) -> Height:
    """Height of the cloud ``xyz`` (N, 3) above ``ground_z`` (or above its own base)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    radius = spacing_factor * median_spacing(xyz)
    keep = cluster_inliers(xyz, radius, min(min_cluster, max(len(xyz) // 10, 1)))
    z = xyz[keep, 2]
    top = float(z.max())
    if ground_z is None:
        ground, where = float(z.min()), "lowest point of the cloud (its base)"
    else:
        ground, where = float(ground_z), "given ground height (plot map)"
    method = (f"max z above {where}, after dropping clusters of < {min_cluster} points in the "
              f"{radius:.4f} m radius graph ({spacing_factor:g} x median spacing)")
    return Height(top - ground, top, ground, method, keep)
