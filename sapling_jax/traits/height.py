"""Stem height: the highest point above a local ground estimate, robust to isolated outliers.

Outliers (NeRF floaters, stray returns) are points in small clusters: the graph joining points closer
than ``r = k_r · median nearest-neighbour spacing`` is split into connected components and components
of fewer than ``min_cluster`` points are dropped. ``k_r`` is large (10) because sparsely sampled leaves
and twig tips sit several spacings from the rest of the sapling. Height is then ``max z − z_ground`` over the rest, with
``z_ground`` given (plot map), else the cloud's own ground at its stem where it holds one (a TLS column, a NeRF
export with its ground: :func:`own_ground`), else the lowest remaining point (the cloud's base: a segmented tree). On
a slope the lowest point of a column with ground lies downhill of the stem (+6 cm on the demo's s01 TLS column). A
percentile would bias the height low (−1.7 cm at the 99th percentile on a 1 m sapling), so none is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from sapling_jax.geometry.ground import LocalGround, ground_at_stem, ground_grid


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


def own_ground(xyz: np.ndarray, band: float = 0.15, axis_radius: float = 0.15, cell_m: float = 0.1,
               min_cover: float = 0.5, max_rms: float = 0.02) -> LocalGround | None:
    """The ground a cloud ``xyz`` (N, 3) holds around its stem, or None where it holds none.

    The stem is looked for (:func:`~sapling_jax.geometry.ground.ground_at_stem`, the cloud as its own map) within
    ``axis_radius`` of the median ``xy`` of the points more than ``band`` above the cloud's lower envelope. The
    plane found there is taken for the ground only if it is one: fitted (not the envelope's fallback), its
    residuals' spread ≤ ``max_rms``, its returns (within 3 σ) filling ≥ ``min_cover`` of the ``cell_m`` cells of
    its disc, and no more than 3 σ (≥ 3 cm) above the lowest point near the stem. A segmented tree's base (a
    stem's lowest slice, low branches) fails the spread, the cover or the last test."""
    xyz = np.asarray(xyz, np.float64)
    if len(xyz) < 30:
        return None
    grid = ground_grid(xyz)
    above = xyz[:, 2] > grid.height_at(xyz) + band
    if above.sum() < 10:
        return None
    lg, at_stem = ground_at_stem(xyz, xyz, np.median(xyz[above, :2], axis=0), grid, axis_radius)
    if not at_stem or not lg.method.startswith("plane") or lg.rms_m > max_rms:
        return None
    d = xyz[:, :2] - np.asarray(lg.xy)
    r = np.linalg.norm(d, axis=1)
    on = (r <= lg.radius_m) & (np.abs(xyz[:, 2] - lg.height_at(xyz)) <= 3.0 * lg.rms_m)
    cells = len(np.unique(np.floor(d[on] / cell_m).astype(np.int64), axis=0))
    if cells < min_cover * np.pi * (lg.radius_m / cell_m) ** 2:
        return None
    base = xyz[r <= axis_radius, 2].min()
    return lg if lg.z - base <= max(3.0 * lg.rms_m, 0.03) else None


def stem_height(xyz: np.ndarray, ground_z: float | None = None, spacing_factor: float = 10.0,
                min_cluster: int = 10) -> Height:
    """Height of the cloud ``xyz`` (N, 3) above ``ground_z`` (else its own ground, :func:`own_ground`, else its
    lowest point)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    radius = spacing_factor * median_spacing(xyz)
    keep = cluster_inliers(xyz, radius, min(min_cluster, max(len(xyz) // 10, 1)))
    z = xyz[keep, 2]
    top = float(z.max())
    own = own_ground(xyz[keep]) if ground_z is None else None
    if own is not None:
        ground, where = own.z, f"the cloud's own ground at its stem ({own.method})"
    elif ground_z is None:
        ground, where = float(z.min()), "lowest point of the cloud (its base; no ground of its own found)"
    else:
        ground, where = float(ground_z), "given ground height (plot map)"
    method = (f"max z above {where}, after dropping clusters of < {min_cluster} points in the "
              f"{radius:.4f} m radius graph ({spacing_factor:g} x median spacing)")
    return Height(top - ground, top, ground, method, keep)
