"""Per-point geometric features for the leaf/wood split (xyz only: no colour, no normals).

For each point ``p`` and each neighbourhood size ``k`` the covariance of its ``k`` nearest neighbours has
eigenvalues ``λ1 ≥ λ2 ≥ λ3`` (eigenvectors ``e1, e3``); the features are the dimensionality triple
linearity ``(λ1 − λ2)/λ1``, planarity ``(λ2 − λ3)/λ1``, sphericity ``λ3/λ1``, the verticality of the axis
``|e1·z|`` and of the surface normal ``|e3·z|``, the neighbourhood radius over the cloud's median spacing
``s`` (log), and the offset of ``p`` from the neighbourhood centroid over that radius. Two more: the
line support ``max_q |{n : dist(n, line(p, q)) ≤ τ}| / k`` (``τ = line_tol · s``: a twig is a row of points
along one line, a leaf blade a patch), and the relative height ``(z − z_min) / H``.
Dimensionless throughout, so one classifier serves a 0.5 m and a 2.5 m sapling.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

SCALES = (8, 16, 32)


def feature_names(scales=SCALES) -> list[str]:
    per = ("linearity", "planarity", "sphericity", "axis_z", "normal_z", "log_radius", "offset")
    return [f"{name}@{k}" for k in scales for name in per] + ["line_support", "height"]


def _covariance_features(xyz: np.ndarray, nbr: np.ndarray, s: float) -> np.ndarray:
    q = xyz[nbr]  # (N, k, 3)
    centre = q.mean(axis=1)
    dq = q - centre[:, None]
    cov = np.matmul(dq.transpose(0, 2, 1), dq) / nbr.shape[1]
    w, v = np.linalg.eigh(cov)  # ascending
    l3, l2, l1 = (np.maximum(w[:, i], 1e-18) for i in range(3))
    radius = np.linalg.norm(q[:, -1] - xyz, axis=1)
    return np.stack([(l1 - l2) / l1, (l2 - l3) / l1, l3 / l1, np.abs(v[:, 2, 2]), np.abs(v[:, 2, 0]),
                     np.log(np.maximum(radius, 1e-9) / s),
                     np.linalg.norm(xyz - centre, axis=1) / np.maximum(radius, 1e-12)], axis=1)


def line_support(xyz: np.ndarray, nbr: np.ndarray, tol: float) -> np.ndarray:
    """(N,) fraction of the ``k`` neighbours within ``tol`` of the best line through ``p`` and a neighbour."""
    d = (xyz[nbr[:, 1:]] - xyz[:, None]).astype(np.float32)  # (N, k-1, 3) offsets (self excluded), local
    norm2 = np.einsum("nbi,nbi->nb", d, d)
    u = d / np.sqrt(np.maximum(norm2, 1e-24))[:, :, None]
    along = np.matmul(u, d.transpose(0, 2, 1))  # (N, candidate a, neighbour b)
    perp2 = norm2[:, None, :] - along**2
    return (perp2 <= tol * tol).sum(axis=2).max(axis=1) / nbr.shape[1]


def neighbours(xyz: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(distances, indices), each (N, k), of every point's ``k`` nearest neighbours (itself first)."""
    d, j = cKDTree(xyz).query(xyz, k=min(k, len(xyz)), workers=-1)
    return d.reshape(len(xyz), -1), j.reshape(len(xyz), -1)


def point_features(xyz: np.ndarray, scales=SCALES, line_k: int = 16, line_tol: float = 0.25,
                   height_m: float | None = None, base_z: float | None = None,
                   knn: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(N, F) features of :func:`feature_names` for the cloud ``xyz`` (N, 3); ``knn`` = :func:`neighbours`
    with at least ``max(scales)`` columns (computed when None)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    kmax = min(max(max(scales), line_k), len(xyz))
    d, nbr = neighbours(xyz, kmax) if knn is None else knn
    s = float(np.median(d[:, 1]))
    cols = [_covariance_features(xyz, nbr[:, :min(k, kmax)], s) for k in scales]
    cols.append(line_support(xyz, nbr[:, :min(line_k, kmax)], line_tol * s)[:, None])
    z0 = float(xyz[:, 2].min()) if base_z is None else float(base_z)
    h = float(np.ptp(xyz[:, 2])) if height_m is None else float(height_m)
    cols.append(((xyz[:, 2] - z0) / max(h, 1e-9))[:, None])
    return np.concatenate(cols, axis=1)


def ball_feature_names(radii_m) -> list[str]:
    per = ("linearity", "planarity", "sphericity", "axis_z", "normal_z", "offset", "dimension")
    return [f"{name}@{100 * r:g}cm" for r in radii_m for name in per]


def ball_moments(xyz: np.ndarray, d: np.ndarray, nbr: np.ndarray,
                 radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Count ``n``, covariance eigenvalues (ascending ``λ3 ≤ λ2 ≤ λ1``), eigenvectors (columns) and the
    centroid offset of the neighbours within the metric ``radius`` of each point (of its ``nbr`` (N, k)
    nearest, distances ``d``)."""
    w = (d <= radius).astype(np.float32)
    n = w.sum(axis=1)
    q = (xyz[nbr] - xyz[:, None]).astype(np.float32)  # local offsets keep float32 exact enough
    centre = np.einsum("nk,nki->ni", w, q) / n[:, None]
    dq = (q - centre[:, None]) * np.sqrt(w)[:, :, None]
    cov = np.matmul(dq.transpose(0, 2, 1), dq) / n[:, None, None]
    ev, v = np.linalg.eigh(cov.astype(np.float64))
    return n, np.maximum(ev, 1e-18), v, centre


def ball_features(xyz: np.ndarray, d: np.ndarray, nbr: np.ndarray, radius: float,
                  moments: tuple | None = None) -> np.ndarray:
    """(N, 7) covariance features of the neighbours within the metric ``radius`` of each point (of its
    ``nbr`` (N, k) nearest, distances ``d``): linearity, planarity, sphericity, ``|e1·z|``, ``|e3·z|``, the
    centroid's offset over ``radius`` and the local dimension ``D = log2(n(r) / n(r/2))`` (1 on a line, 2 on a
    surface). Unlike a ``k``-neighbourhood the ball spans the same surface at any sampling density.
    ``moments``: :func:`ball_moments` of the same ball (computed when None)."""
    n, ev, v, centre = ball_moments(xyz, d, nbr, radius) if moments is None else moments
    l3, l2, l1 = ev[:, 0], ev[:, 1], ev[:, 2]
    half = np.maximum((d <= radius / 2).sum(axis=1), 1)
    return np.stack([(l1 - l2) / l1, (l2 - l3) / l1, l3 / l1, np.abs(v[:, 2, 2]), np.abs(v[:, 2, 0]),
                     np.linalg.norm(centre, axis=1) / radius, np.log2(n / half)], axis=1)


def extent_feature_names(radii_m) -> list[str]:
    per = ("log_count", "spread1", "spread3")
    return [f"{name}@{100 * r:g}cm" for r in radii_m for name in per] + [
        f"axis_consistency@{100 * a:g}-{100 * b:g}cm" for a, b in zip(radii_m[:-1], radii_m[1:])]


def extent_features(n: np.ndarray, ev: np.ndarray, radius: float, spacing: float) -> np.ndarray:
    """(N, 3) absolute size of a ball's content on a grid of ``spacing`` ``s``: ``log(n / (r/s))`` (``log 2``
    for a line through the ball, ``log(π r / s)`` for a surface: a twig's voxels vs a leaf's or a clump's),
    and ``√λ1 / r``, ``√λ3 / r`` (a stem's thickness shows in λ3, not in the eigenvalue ratios)."""
    return np.stack([np.log(n / (radius / spacing)), np.sqrt(ev[:, 2]) / radius, np.sqrt(ev[:, 0]) / radius], axis=1)


def axis_consistency(e1_a: np.ndarray, e1_b: np.ndarray) -> np.ndarray:
    """(N,) ``|e1(r_a) · e1(r_b)|``: a branch keeps its principal axis from one ball to the next, a leaf
    cluster does not."""
    return np.abs(np.einsum("ni,ni->n", e1_a, e1_b))


def forest_depths(pred: np.ndarray) -> np.ndarray:
    """(V,) hops from each node of the forest ``pred`` (parent index, < 0 at a root) to its root, by pointer
    doubling (``log2`` of the deepest path numpy passes)."""
    n = len(pred)
    depth, anc = (pred >= 0).astype(np.int64), np.where(pred < 0, np.arange(n), pred)
    while np.any(anc[anc] != anc):
        depth, anc = depth + depth[anc], anc[anc]
    return depth


def depth_levels(depth: np.ndarray) -> list[np.ndarray]:
    """Node indices grouped by depth, shallowest first."""
    order = np.argsort(depth, kind="stable")
    return np.split(order, np.flatnonzero(np.diff(depth[order])) + 1)


def subtree_sizes(pred: np.ndarray) -> np.ndarray:
    """(V,) number of nodes in each node's subtree of the forest ``pred``: each depth level adds its counts
    to its parents, deepest first."""
    count = np.ones(len(pred))
    for level in depth_levels(forest_depths(pred))[:0:-1]:
        np.add.at(count, pred[level], count[level])
    return count


def flow_feature_names() -> list[str]:
    return ["flow_max@8", "flow_max@32", "flow_mean@16", "geodesic_ratio"]


def path_forest(xyz: np.ndarray, d: np.ndarray, nbr: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(V,) parent of each point in the shortest-path forest from the lowest point of every connected component
    of the graph of neighbours within ``radius`` (edge cost ``d²``, so a path steps from neighbour to neighbour
    along a tube rather than jumping; < 0 at a root) and (V,) each point's root."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components, dijkstra

    n, k = nbr.shape
    ok = (d[:, 1:] <= radius).ravel()
    rows, cols = np.repeat(np.arange(n), k - 1)[ok], nbr[:, 1:].ravel()[ok]
    graph = csr_matrix((d[:, 1:].ravel()[ok] ** 2 + 1e-18, (rows, cols)), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    order = np.lexsort((xyz[:, 2], comp))
    roots = order[np.r_[0, np.flatnonzero(np.diff(comp[order])) + 1]]
    _, pred, _ = dijkstra(graph, directed=False, indices=roots, min_only=True, return_predecessors=True)
    return pred, roots[comp]


def flow_features(xyz: np.ndarray, d: np.ndarray, nbr: np.ndarray, radius: float,
                  forest: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(N, 4) connectivity of ``xyz`` (its ``nbr`` nearest, distances ``d``) along the graph of neighbours
    within ``radius``: in the shortest-path forest :func:`path_forest` (given as ``forest`` or computed), the
    subtree size ``S_v`` counts the points whose path to the base runs through ``v`` (wood carries every leaf
    beyond it, a leaf only its own blade: the path-frequency cue of Vicari et al. 2019). Features: ``max log2 S``
    over the 8 and 32 nearest, ``mean log2 S`` over 16 (a path is one point wide, its neighbours read it)
    and the path length over the Euclidean distance to the component's root (a branch is a straight path,
    a leaf hangs off one; 1 within ``radius`` of the root)."""
    pred, root = path_forest(xyz, d, nbr, radius) if forest is None else forest
    length = np.zeros(len(xyz))
    for level in depth_levels(forest_depths(pred))[1:]:
        length[level] = length[pred[level]] + np.linalg.norm(xyz[level] - xyz[pred[level]], axis=1)
    s = np.log2(subtree_sizes(pred))
    euclid = np.linalg.norm(xyz - xyz[root], axis=1)
    return np.stack([s[nbr[:, :8]].max(axis=1), s[nbr[:, :32]].max(axis=1), s[nbr[:, :16]].mean(axis=1),
                     np.where(euclid > radius, length / np.maximum(euclid, 1e-12), 1.0)], axis=1)


def close_wood_gaps(wood: np.ndarray, pred: np.ndarray, xyz: np.ndarray, gap_m: float) -> np.ndarray:
    """(V,) ``wood`` with every gap of at most ``gap_m`` along the forest ``pred`` closed: node ``v`` joins when
    ``d↓(v) + d↑(v) ≤ gap_m``, with ``d↓`` the path length down to its nearest ``wood`` descendant and ``d↑``
    up to its nearest ``wood`` ancestor (0 on ``wood``). A twig between the stem and a wood voxel further out
    is wood whatever its own score (a leaf's path to the stem runs through the twig it hangs on, not the
    other way round)."""
    levels = depth_levels(forest_depths(pred))
    edge = np.zeros(len(pred))
    child = pred >= 0
    edge[child] = np.linalg.norm(xyz[child] - xyz[pred[child]], axis=1)
    down = np.where(wood, 0.0, np.inf)
    for level in levels[:0:-1]:  # deepest first: a parent is at most its children's distance plus the edge
        np.minimum.at(down, pred[level], down[level] + edge[level])
    up = np.where(wood, 0.0, np.inf)
    for level in levels[1:]:
        up[level] = np.where(wood[level], 0.0, up[pred[level]] + edge[level])
    return wood | (down + up <= gap_m)


def path_context_feature_names(lengths_m) -> list[str]:
    return [f"{name}@{100 * length:g}cm" for length in lengths_m for name in ("p_up_mean", "p_down_max", "p_bridge")]


def path_context(p: np.ndarray, pred: np.ndarray, xyz: np.ndarray, lengths_m) -> np.ndarray:
    """(V, 3 L) a previous stage's ``P`` seen along the path forest ``pred``, each node's neighbours on it weighed
    ``γ = exp(−s / ℓ)`` at path length ``s`` (per ``ℓ`` of ``lengths_m``): the weighted mean of ``P`` over its
    ancestors (towards the stem base), the weighted max ``D↓`` over its descendants and ``min(U↑, D↓)`` with
    ``U↑`` the weighted max over its ancestors: a twig has wood on both sides along the path, a leaf at most
    on the stem side (roots: their own ``P`` stands for the missing side)."""
    levels = depth_levels(forest_depths(pred))
    child = pred >= 0
    parent = np.where(child, pred, np.arange(len(pred)))
    edge = np.zeros(len(pred))
    edge[child] = np.linalg.norm(xyz[child] - xyz[pred[child]], axis=1)
    has_child = np.zeros(len(pred), dtype=bool)
    has_child[pred[child]] = True
    cols = []
    for length in lengths_m:
        g = np.exp(-edge / length)
        s, w, u = p.astype(np.float64), np.ones(len(p)), p.astype(np.float64)
        for level in levels[1:]:  # shallowest first: the ancestors are done
            up = parent[level]
            s[level] = p[level] + g[level] * s[up]
            w[level] = 1.0 + g[level] * w[up]
            u[level] = np.maximum(p[level], g[level] * u[up])
        below = np.zeros(len(p))
        d = p.astype(np.float64)
        for level in levels[:0:-1]:  # deepest first: the descendants are done
            d[level] = np.maximum(p[level], below[level])
            np.maximum.at(below, pred[level], g[level] * d[level])
        down = np.where(has_child, below, p)  # a tip: its own P
        up_max = np.where(child, g * u[parent], p)
        cols += [np.where(child, s[parent] / w[parent], p), down, np.minimum(up_max, down)]
    return np.stack(cols, axis=1)
