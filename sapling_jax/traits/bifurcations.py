"""Bifurcations of a topology tree: nodes of degree ≥ 3 (the paper) and Σ(degree − 2) (= tips − 1).

Junctions closer than ``join_m`` along the tree count as one branch point (``deg3``): a whorl, or two laterals
leaving at one node, is cut by the node sampling into several degree-3 nodes a node spacing apart.
``sum`` is unchanged by the join (merging junctions i, j joined by one edge: (d_i − 2) + (d_j − 2) = d_ij − 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from sapling_jax.traits.topology import TreeGraph, prune


@dataclass
class Bifurcations:
    deg3: int  # number of nodes with degree >= 3
    sum: int  # Σ over those nodes of (degree − 2)
    tips: int


def junction_groups(tree: TreeGraph, join_m: float = 0.0) -> np.ndarray:
    """(K,) group id of each degree-≥3 node (−1 elsewhere): junctions within ``join_m`` along the tree share one."""
    deg = tree.degree
    junctions = np.flatnonzero(deg >= 3)
    group = np.full(len(deg), -1, dtype=np.int64)
    group[junctions] = junctions
    if join_m <= 0 or len(junctions) == 0:
        return group
    length = tree.edge_length
    for j in tree.order():  # parents first: a junction joins the group of the next junction up, if near
        if deg[j] < 3:
            continue
        u, walked = int(j), 0.0
        while tree.parent[u] >= 0:
            walked += length[u]
            u = int(tree.parent[u])
            if walked >= join_m:
                break
            if deg[u] >= 3:
                group[j] = group[u]
                break
    return group


def count_bifurcations(tree: TreeGraph, join_m: float = 0.0) -> Bifurcations:
    deg = tree.degree
    junction = deg >= 3
    n_points = len(np.unique(junction_groups(tree, join_m)[junction]))
    return Bifurcations(n_points, int((deg[junction] - 2).sum()), len(tree.tips()))


def bifurcation_points(tree: TreeGraph, join_m: float = 0.0) -> np.ndarray:
    """(B, 3) one point per counted bifurcation: the mean of its joined junction nodes (``deg3`` = B)."""
    group = junction_groups(tree, join_m)
    ids = np.unique(group[group >= 0])
    return np.array([tree.nodes[group == g].mean(axis=0) for g in ids]).reshape(-1, 3)


@dataclass
class JunctionMatch:
    """Bifurcation points against true branch nodes: where a count differs from the truth."""

    split: int  # points beyond the first that share one true node (one branching event counted twice)
    false: int  # points with no true node within the radius
    missed: int  # true nodes with no point within the radius


def match_junctions(points: np.ndarray, truth: np.ndarray, radius_m: float) -> JunctionMatch:
    """Each point (B, 3) is assigned to its nearest true branch node (T, 3) when closer than ``radius_m``."""
    points, truth = np.asarray(points, float).reshape(-1, 3), np.asarray(truth, float).reshape(-1, 3)
    if len(points) == 0 or len(truth) == 0:
        return JunctionMatch(0, len(points), len(truth))
    d, j = cKDTree(truth).query(points)
    hits = np.bincount(j[d < radius_m], minlength=len(truth))
    d_truth, _ = cKDTree(points).query(truth)
    return JunctionMatch(int(np.maximum(hits - 1, 0).sum()), int((d >= radius_m).sum()),
                         int((d_truth >= radius_m).sum()))


@dataclass
class PruningCurve:
    """Bifurcation counts after pruning twigs shorter than each length (m)."""

    length_m: np.ndarray
    deg3: np.ndarray
    sum: np.ndarray
    tips: np.ndarray


def pruning_curve(tree: TreeGraph, lengths_m, join_m: float = 0.0) -> PruningCurve:
    """Counts over increasing pruning lengths; each step prunes the previous (pruning is monotone)."""
    lengths = np.sort(np.asarray(lengths_m, dtype=np.float64))
    rows, current = [], tree
    for length in lengths:
        current = prune(current, float(length))
        b = count_bifurcations(current, join_m)
        rows.append((b.deg3, b.sum, b.tips))
    a = np.asarray(rows, dtype=np.int64).reshape(-1, 3)
    return PruningCurve(lengths, a[:, 0], a[:, 1], a[:, 2])
