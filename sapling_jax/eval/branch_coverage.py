"""How much of a true skeleton's thin-branch length a reconstructed cloud covers.

The skeleton is a graph of nodes ``x_i`` with radii ``r_i`` and edges ``(i, j)``; an edge is *thin* when
``max(r_i, r_j) ≤ r_max`` (default 5 mm, the branches a NeRF on CPU budgets tends to lose). Each thin
edge is sampled every ``spacing`` metres along its axis; the coverage is the length fraction

    coverage = |{s : d(s, P) < τ}| / |{s}|        (d = nearest cloud point, τ = 1 cm by default)

— a branch of radius ``r ≤ τ`` counts as present where any cloud point lies on or near its surface.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def thin_edge_samples(nodes_xyz, edges, radius_m, r_max: float = 0.005, spacing: float = 0.002) -> np.ndarray:
    """Points every ``spacing`` m along the edges whose both end radii are ``≤ r_max``, (S, 3)."""
    x = np.asarray(nodes_xyz, np.float64)
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    r = np.asarray(radius_m, np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or len(r) != len(x):
        raise ValueError(f"skeleton: {x.shape} nodes with {len(r)} radii")
    thin = e[np.maximum(r[e[:, 0]], r[e[:, 1]]) <= r_max]
    out = []
    for a, b in thin:
        n = max(int(np.ceil(np.linalg.norm(x[b] - x[a]) / spacing)), 1)
        s = (np.arange(n) + 0.5) / n
        out.append(x[a] + s[:, None] * (x[b] - x[a]))
    return np.concatenate(out) if out else np.zeros((0, 3))


def branch_coverage(cloud_xyz, nodes_xyz, edges, radius_m, r_max: float = 0.005, tol: float = 0.01,
                    spacing: float = 0.002) -> dict:
    """``coverage`` (length fraction of the thin edges within ``tol`` of the cloud; 0 for an empty cloud),
    ``thin_length_m`` (their total length) and the parameters."""
    s = thin_edge_samples(nodes_xyz, edges, radius_m, r_max, spacing)
    x, e, r = np.asarray(nodes_xyz, np.float64), np.asarray(edges, np.int64).reshape(-1, 2), np.asarray(radius_m)
    thin = e[np.maximum(r[e[:, 0]], r[e[:, 1]]) <= r_max]
    if len(s) == 0:
        raise ValueError(f"the skeleton has no edge of radius <= {r_max} m")
    p = np.asarray(cloud_xyz, np.float64).reshape(-1, 3)
    covered = np.zeros(len(s), bool) if len(p) == 0 else cKDTree(p).query(s, k=1, workers=-1)[0] < tol
    length = float(np.linalg.norm(x[thin[:, 1]] - x[thin[:, 0]], axis=1).sum())
    return {"coverage": float(covered.mean()), "thin_length_m": length, "r_max_m": r_max, "tol_m": tol}
