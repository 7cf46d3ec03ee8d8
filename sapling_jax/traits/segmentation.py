"""Leaf/wood split, ``LWR = |L| / |W|``, by one of three rules.

``tip-radius`` (the paper): leaf ``L`` = points within ``r`` of a terminal node, wood ``W`` = the rest.
One KD-tree query gives every point's distance to its nearest tip, so the rule for any radius (and the
whole sensitivity sweep) is a comparison; the paper's pipeline ran one radius search per point in Python.

``features`` (the project's default): leaf = points whose wood probability from local geometric features
(``features``, ``classifier``) is at most a threshold; ``score`` is that probability.

``subtree``: leaf = points whose over-skeleton node lies on a terminal subtree shorter than ``ℓ``
(the node's reach, its longest path down to a tip, is at most ``ℓ``). On leafy clouds the contraction
pulls the leaves into the twigs, so a leaf is rarely a tip of its own and the tip rule calls ~all points
wood; the subtree rule labels the whole leaf-bearing end of each twig instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from sapling_jax.traits.topology import TreeGraph


@dataclass
class LeafWood:
    leaf: np.ndarray  # (N,) bool: score <= radius_m
    radius_m: float  # threshold on ``score``: the tip radius r, or the subtree length ℓ
    radius_method: str
    tips: np.ndarray  # (T, 3) terminal nodes used
    score: np.ndarray  # (N,) distance to the nearest tip (tip-radius), reach of the point's node (subtree)
    # or wood probability (features); leaf = score <= radius_m
    rule: str = "tip-radius"
    other: np.ndarray | None = None  # (N,) bool: neither leaf nor wood (the ground under a TLS/NeRF sapling)

    @property
    def n_leaf(self) -> int:
        return int(self.leaf.sum())

    @property
    def n_wood(self) -> int:
        return int((~self.leaf).sum()) - self.n_other

    @property
    def n_other(self) -> int:
        return 0 if self.other is None else int(self.other.sum())

    @property
    def lwr(self) -> float:
        return leaf_wood_ratio(self.n_leaf, self.n_wood)


def leaf_wood_ratio(n_leaf: int, n_wood: int) -> float:
    """``N_leaf / N_wood`` (inf when there is no wood)."""
    return float(n_leaf / n_wood) if n_wood else float("inf")


def tip_distance(xyz: np.ndarray, tips: np.ndarray) -> np.ndarray:
    """(N,) Euclidean distance from each point to its nearest tip (inf when there are no tips)."""
    if len(tips) == 0:
        return np.full(len(xyz), np.inf)
    d, _ = cKDTree(tips).query(xyz, k=1, workers=-1)
    return d


def tip_extent_radius(tree: TreeGraph, points: np.ndarray, contracted: np.ndarray, quantile: float = 0.9) -> float:
    """Data-derived radius: the size of what a tip stands for.

    Each sampled point ``points[i]`` contracts to ``contracted[i]``; it belongs to the tree node nearest to
    its contracted position. For every tip, the ``quantile`` of the distances from the tip to the original
    positions of its points measures the structure that collapsed into it (a leaf blade: centimetres; a
    bare twig: millimetres); the radius is the median over tips.
    """
    tips = tree.tips()
    if len(tips) == 0:
        return 0.0
    _, node = cKDTree(tree.nodes).query(contracted, k=1, workers=-1)
    is_tip = np.zeros(len(tree.nodes), dtype=bool)
    is_tip[tips] = True
    own = np.flatnonzero(is_tip[node])
    if len(own) == 0:
        return 0.0
    d = np.linalg.norm(points[own] - tree.nodes[node[own]], axis=1)
    order = np.argsort(node[own], kind="stable")
    groups = np.split(d[order], np.flatnonzero(np.diff(node[own][order])) + 1)
    return float(np.median([np.quantile(g, quantile) for g in groups]))


def segment_leaves(xyz: np.ndarray, tree: TreeGraph, radius_m: float | None = 0.012,
                   contraction: tuple[np.ndarray, np.ndarray] | None = None, quantile: float = 0.9) -> LeafWood:
    """Tip-radius leaf/wood split of ``xyz`` (N, 3) with the tips of ``tree``.

    ``radius_m`` None takes the data-derived :func:`tip_extent_radius` of ``contraction`` =
    (sampled points, their contracted positions).
    """
    tips = tree.nodes[tree.tips()]
    d = tip_distance(xyz, tips)
    if radius_m is None:
        if contraction is None:
            raise ValueError("the data-derived radius needs the contraction (points, contracted)")
        r = tip_extent_radius(tree, *contraction, quantile=quantile)
        method = f"data: median over tips of the {quantile:g}-quantile extent of the points contracted into each"
    else:
        r, method = float(radius_m), "given"
    return LeafWood(d <= r, r, method, tips, d)


def subtree_reach(tree: TreeGraph) -> np.ndarray:
    """(K,) longest path length from each node down to a tip of its subtree (0 at tips)."""
    length = tree.edge_length
    reach = np.zeros(len(tree.nodes))
    for u in tree.order()[::-1]:  # children before parents
        p = tree.parent[u]
        if p >= 0:
            reach[p] = max(reach[p], reach[u] + length[u])
    return reach


def point_nodes(xyz: np.ndarray, tree: TreeGraph, points: np.ndarray, contracted: np.ndarray) -> np.ndarray:
    """(N,) tree node of each point of ``xyz``: the node nearest to the contracted position of the nearest
    contracted sample (``points[i]`` contracts to ``contracted[i]``)."""
    _, sample = cKDTree(points).query(xyz, k=1, workers=-1)
    _, node = cKDTree(tree.nodes).query(contracted, k=1, workers=-1)
    return node[sample]


def terminal_bushiness(tree: TreeGraph, reach: np.ndarray, length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Per node: the root of its maximal terminal subtree (reach <= ``length_m``; −1 outside) and that
    subtree's bushiness = total edge length / reach (1 for an unbranched twig; leaves make it bushy)."""
    top = np.where(reach <= length_m, np.arange(len(reach)), -1)
    for u in tree.order():  # parents first: a node joins its parent's subtree when the parent is terminal too
        p = tree.parent[u]
        if p >= 0 and top[u] >= 0 and top[p] >= 0:
            top[u] = top[p]
    inside = top >= 0
    total = np.bincount(top[inside], weights=tree.edge_length[inside], minlength=len(reach))
    return top, total / np.maximum(reach, 1e-9)


def median_bushiness(tree: TreeGraph, reach: np.ndarray, node: np.ndarray, length_m: float) -> float:
    """Point-weighted median bushiness of the terminal subtrees (reach <= ``length_m``) that hold the points
    whose tree node is ``node``; 0 when no point lies on one."""
    on = reach[node] <= length_m
    if not on.any():
        return 0.0
    top, bush = terminal_bushiness(tree, reach, length_m)
    return float(np.median(bush[top[node[on]]]))


def segment_subtrees(xyz: np.ndarray, tree: TreeGraph, contraction: tuple[np.ndarray, np.ndarray],
                     length_m: float, min_bushiness: float = 1.6) -> LeafWood:
    """Leaf = points of ``xyz`` (N, 3) whose over-skeleton node has a reach of at most ``length_m``.

    Leaf-off check: where the point-weighted median bushiness of the terminal subtrees is below
    ``min_bushiness`` the twig ends are bare (synthetic winter saplings: 1.3–1.4, summer: 2.4–2.8) and
    no point is leaf; ``radius_method`` says so.
    """
    reach = subtree_reach(tree)
    node = point_nodes(xyz, tree, *contraction)
    score = reach[node]
    leaf = score <= length_m
    median = median_bushiness(tree, reach, node, length_m)
    method = f"given; terminal-subtree bushiness {median:.2f}"
    if median < min_bushiness:
        leaf = np.zeros(len(xyz), dtype=bool)
        method = f"leaf-off: terminal-subtree bushiness {median:.2f} < {min_bushiness:g} (bare twigs), no leaf"
    return LeafWood(leaf, float(length_m), method, tree.nodes[tree.tips()], score, "subtree")


def segment_features(xyz: np.ndarray, wood_p: np.ndarray, threshold: float, tree: TreeGraph,
                     contraction: tuple[np.ndarray, np.ndarray], length_m: float, min_bushiness: float = 1.6,
                     method: str = "features", other: np.ndarray | None = None) -> LeafWood:
    """Leaf = points whose (smoothed) wood probability ``wood_p`` is at most ``threshold``; ``other`` (N,)
    bool marks points that are neither (never leaf, not counted as wood).

    The same leaf-off check as :func:`segment_subtrees` (terminal subtrees of ``tree`` shorter than
    ``length_m`` whose median bushiness is below ``min_bushiness`` are bare twigs): then no point is leaf.
    """
    median = median_bushiness(tree, subtree_reach(tree), point_nodes(xyz, tree, *contraction), length_m)
    leaf = wood_p <= threshold
    if other is not None:
        leaf &= ~other
    method = f"{method}; terminal-subtree bushiness {median:.2f}"
    if median < min_bushiness:
        leaf = np.zeros(len(xyz), dtype=bool)
        method = f"leaf-off: terminal-subtree bushiness {median:.2f} < {min_bushiness:g} (bare twigs), no leaf"
    return LeafWood(leaf, float(threshold), method, tree.nodes[tree.tips()], wood_p, "features", other)


def wood_scores(leaf_pred: np.ndarray, labels: np.ndarray, wood_label: int = 0, leaf_label: int = 1,
                other_pred: np.ndarray | None = None) -> dict:
    """Wood-class precision/recall/F1/IoU and balanced accuracy against labels (others ignored); points
    predicted ``other_pred`` (neither class) count as not wood."""
    labelled = (labels == wood_label) | (labels == leaf_label)
    truth_wood = labels[labelled] == wood_label
    pred_wood = ~leaf_pred[labelled]
    if other_pred is not None:
        pred_wood &= ~other_pred[labelled]
    tp = int(np.sum(pred_wood & truth_wood))
    fp = int(np.sum(pred_wood & ~truth_wood))
    fn = int(np.sum(~pred_wood & truth_wood))
    tn = int(np.sum(~pred_wood & ~truth_wood))
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    iou = tp / (tp + fp + fn) if tp + fp + fn else 0.0
    tnr = tn / (tn + fp) if tn + fp else 0.0
    return {"wood_precision": precision, "wood_recall": recall, "wood_f1": f1, "wood_iou": iou,
            "balanced_accuracy": 0.5 * (recall + tnr) if tn + fp and tp + fn else max(recall, tnr)}


def radius_sweep(leaf_wood: LeafWood, radii_m, labels: np.ndarray | None = None) -> list[dict]:
    """n_leaf, n_wood, LWR (and wood scores when ``labels`` are given) for each threshold of the rule
    (tip radius or subtree length)."""
    rows = []
    other = np.zeros(len(leaf_wood.score), dtype=bool) if leaf_wood.other is None else leaf_wood.other
    for r in np.asarray(radii_m, dtype=np.float64):
        leaf = (leaf_wood.score <= r) & ~other
        n_leaf = int(leaf.sum())
        n_wood = len(leaf) - n_leaf - int(other.sum())
        row = {"radius_m": float(r), "n_leaf": n_leaf, "n_wood": n_wood, "lwr": leaf_wood_ratio(n_leaf, n_wood)}
        if labels is not None:
            row.update(wood_scores(leaf, labels, other_pred=other))
        rows.append(row)
    return rows
