"""Bifurcations of a topology tree: nodes of degree ≥ 3 (the paper) and Σ(degree − 2) (= tips − 1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sapling_jax.traits.topology import TreeGraph, prune


@dataclass
class Bifurcations:
    deg3: int  # number of nodes with degree >= 3
    sum: int  # Σ over those nodes of (degree − 2)
    tips: int


def count_bifurcations(tree: TreeGraph) -> Bifurcations:
    deg = tree.degree
    junction = deg >= 3
    return Bifurcations(int(junction.sum()), int((deg[junction] - 2).sum()), len(tree.tips()))


@dataclass
class PruningCurve:
    """Bifurcation counts after pruning twigs shorter than each length (m)."""

    length_m: np.ndarray
    deg3: np.ndarray
    sum: np.ndarray
    tips: np.ndarray


def pruning_curve(tree: TreeGraph, lengths_m) -> PruningCurve:
    """Counts over increasing pruning lengths; each step prunes the previous (pruning is monotone)."""
    lengths = np.sort(np.asarray(lengths_m, dtype=np.float64))
    rows, current = [], tree
    for length in lengths:
        current = prune(current, float(length))
        b = count_bifurcations(current)
        rows.append((b.deg3, b.sum, b.tips))
    a = np.asarray(rows, dtype=np.int64).reshape(-1, 3)
    return PruningCurve(lengths, a[:, 0], a[:, 1], a[:, 2])
