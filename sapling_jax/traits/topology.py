"""Topology graph ``G`` of a skeleton: a rooted tree over skeleton nodes.

Nodes are farthest-point samples of the contracted cloud; edges are the minimum spanning tree of their
k-nearest-neighbour graph (PC-Skeletor's construction). A disconnected kNN graph gives a forest; its
pieces are joined by the shortest edges between them (Borůvka rounds), so there is always one tree,
rooted at its lowest node (the stem base). The tree is kept as a parent array; ``collapse`` removes
degree-2 chains (the paper's topology graph), ``prune`` removes terminal twigs shorter than a length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree


@dataclass
class TreeGraph:
    """A rooted tree: ``parent[i]`` is the parent node of ``i`` (−1 for the root)."""

    nodes: np.ndarray  # (K, 3) float64
    parent: np.ndarray  # (K,) int64
    root: int

    @property
    def edges(self) -> np.ndarray:
        """(K−1, 2) (parent, child) index pairs."""
        child = np.flatnonzero(self.parent >= 0)
        return np.stack([self.parent[child], child], axis=1)

    @property
    def degree(self) -> np.ndarray:
        deg = np.bincount(self.parent[self.parent >= 0], minlength=len(self.nodes))
        return deg + (self.parent >= 0)

    @property
    def edge_length(self) -> np.ndarray:
        """(K,) length of the edge to the parent (0 at the root)."""
        p = np.where(self.parent >= 0, self.parent, np.arange(len(self.parent)))
        return np.linalg.norm(self.nodes - self.nodes[p], axis=1)

    def tips(self) -> np.ndarray:
        """Terminal nodes (degree 1), the root excluded."""
        deg = self.degree
        return np.flatnonzero((deg == 1) & (np.arange(len(deg)) != self.root))

    def order(self) -> np.ndarray:
        """Nodes in breadth-first order from the root (parents before children)."""
        seq = [self.root]
        children = self.children()
        head = 0
        while head < len(seq):
            u = seq[head]
            head += 1
            seq.extend(children[u])
        return np.asarray(seq, dtype=np.int64)

    def children(self) -> list[list[int]]:
        out: list[list[int]] = [[] for _ in range(len(self.parent))]
        for c in np.flatnonzero(self.parent >= 0):
            out[self.parent[c]].append(int(c))
        return out

    def subset(self, keep: np.ndarray) -> TreeGraph:
        """The tree on the nodes ``keep`` (bool mask closed under parents), re-indexed."""
        new_id = np.cumsum(keep) - 1
        parent = self.parent[keep]
        parent = np.where(parent >= 0, new_id[np.maximum(parent, 0)], -1)
        return TreeGraph(self.nodes[keep], parent, int(new_id[self.root]))


def farthest_point_sample(points: np.ndarray, fraction: float = 0.1, minimum: int = 15) -> np.ndarray:
    """PC-Skeletor's node sampling: ``max(fraction·N, minimum)`` farthest points of the contracted cloud."""
    n = min(len(points), max(int(len(points) * fraction), minimum))
    if n >= len(points):
        return points.copy()
    centre = points.mean(axis=0)  # open3d works in float64 but re-centring keeps UTM clouds exact
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points - centre))
    return np.asarray(pcd.farthest_point_down_sample(n).points) + centre


def _join_components(nodes: np.ndarray, graph: sp.csr_matrix) -> sp.csr_matrix:
    """Add the shortest edges between components until the graph is connected (Borůvka)."""
    graph = graph.tolil()
    while True:
        n_comp, label = connected_components(graph, directed=False)
        if n_comp == 1:
            return graph.tocsr()
        for c in range(n_comp):
            inside = np.flatnonzero(label == c)
            outside = np.flatnonzero(label != c)
            d, j = cKDTree(nodes[outside]).query(nodes[inside], k=1)
            i = int(np.argmin(d))
            a, b = inside[i], outside[j[i]]
            if graph[a, b] == 0 and graph[b, a] == 0:
                graph[a, b] = max(d[i], 1e-12)


def node_labels(nodes: np.ndarray, contracted: np.ndarray) -> np.ndarray:
    """(M,) the node each contracted point stands for: its nearest node (Cao et al. 2010 §5)."""
    return cKDTree(nodes).query(contracted)[1].astype(np.int64)


def build_tree(nodes: np.ndarray, k: int = 15) -> TreeGraph:
    """MST over the kNN graph of ``nodes`` (K, 3), joined into one tree rooted at the lowest node."""
    nodes = np.asarray(nodes, dtype=np.float64)
    K = len(nodes)
    if K == 1:
        return TreeGraph(nodes, np.array([-1]), 0)
    kk = min(k + 1, K)
    d, j = cKDTree(nodes).query(nodes, k=kk)
    rows = np.repeat(np.arange(K), kk - 1)
    w = np.maximum(d[:, 1:].ravel(), 1e-12)  # coincident nodes still need an edge
    knn = sp.csr_matrix((w, (rows, j[:, 1:].ravel())), shape=(K, K))
    mst = minimum_spanning_tree(knn)
    mst = _join_components(nodes, mst + mst.T)
    root = int(np.argmin(nodes[:, 2]))
    _, pred = breadth_first_order(mst, root, directed=False, return_predecessors=True)
    parent = np.where(pred < 0, -1, pred).astype(np.int64)
    parent[root] = -1
    return TreeGraph(nodes, parent, root)


def _tip_chains(tree: TreeGraph) -> list[tuple[int, list[int], float]]:
    """For each tip: (junction it hangs from, chain nodes tip→junction exclusive, chain length)."""
    deg = tree.degree
    length = tree.edge_length
    out = []
    for t in tree.tips():
        chain, total, u = [], 0.0, int(t)
        while u != tree.root and deg[u] <= 2:
            chain.append(u)
            total += length[u]
            u = int(tree.parent[u])
        if deg[u] >= 3:  # chains that reach the root make the tree a path: nothing to prune
            out.append((u, chain, total))
    return out


def _drop_twigs(tree: TreeGraph, is_twig) -> TreeGraph:
    """Remove terminal chains with ``is_twig(chain, length)`` (chain: original node ids), repeatedly, keeping
    each junction's longest chain where all of its children would go (no branch is shortened)."""
    ids = np.arange(len(tree.nodes))
    while True:
        deg = tree.degree
        by_junction: dict[int, list[tuple[list[int], float]]] = {}
        for j, chain, total in _tip_chains(tree):
            if is_twig(ids[chain], total):
                by_junction.setdefault(j, []).append((chain, total))
        drop = np.zeros(len(tree.nodes), dtype=bool)
        for j, short in by_junction.items():
            n_child = deg[j] - (0 if j == tree.root else 1)
            if len(short) >= n_child:  # all children are twigs: keep the longest
                short = sorted(short, key=lambda s: s[1])[:-1]
            for chain, _ in short:
                drop[chain] = True
        if not drop.any():
            return tree
        tree, ids = tree.subset(~drop), ids[~drop]


def prune(tree: TreeGraph, min_length: float) -> TreeGraph:
    """Remove terminal twigs shorter than ``min_length`` m, repeatedly, keeping each branch's longest twig.

    Where every child of a junction is a short twig the longest one stays, so pruning shortens no
    branch; it only removes side twigs.
    """
    if min_length <= 0:
        return tree
    return _drop_twigs(tree, lambda chain, total: total < min_length)


def node_share(nodes: np.ndarray, contracted: np.ndarray, flag: np.ndarray) -> np.ndarray:
    """(K,) share of the contracted points standing for each node (:func:`node_labels`) with ``flag`` (M,) set
    (0 where a node stands for none)."""
    label = node_labels(nodes, contracted)
    n = np.bincount(label, minlength=len(nodes))
    return np.bincount(label, weights=np.asarray(flag, dtype=np.float64), minlength=len(nodes)) / np.maximum(n, 1)


def prune_spurs(tree: TreeGraph, share: np.ndarray, max_share: float, max_length: float = np.inf) -> TreeGraph:
    """Remove terminal twigs shorter than ``max_length`` m every node of which has ``share`` (K,) above
    ``max_share``.

    With ``share`` the leaf share of the points behind each node: a twig made of needles only is the contracted
    needle envelope of its parent branch (a spur), not a branch; a real branch's nodes stand for its wood too."""
    return _drop_twigs(tree, lambda chain, total: total < max_length and bool(np.all(share[chain] > max_share)))


@dataclass
class Topology:
    """Degree-2 chains collapsed: ``edges`` index ``nodes``; ``chains[s]`` lists the tree nodes of segment s."""

    nodes: np.ndarray  # (T, 3) branch points, tips and root
    tree_index: np.ndarray  # (T,) index of each topology node in the TreeGraph
    edges: np.ndarray  # (S, 2) (parent, child) topology-node indices
    length: np.ndarray  # (S,) path length along the tree
    chains: list[np.ndarray]  # per segment: tree nodes from child end up to (excluding) the parent end
    branch_id: np.ndarray  # (S,)
    branch_order: np.ndarray  # (S,) 0 = stem


def branches(tree: TreeGraph) -> tuple[np.ndarray, np.ndarray]:
    """Per-node branch id and order: the stem (order 0) follows, from the root, the child with the
    longest path to a tip; every other child starts a new branch one order higher."""
    seq = tree.order()
    length = tree.edge_length
    reach = np.zeros(len(seq))  # longest path from the node down to a tip
    for u in seq[::-1]:
        p = tree.parent[u]
        if p >= 0:
            reach[p] = max(reach[p], reach[u] + length[u])
    children = tree.children()
    bid = np.zeros(len(seq), dtype=np.int64)
    bord = np.zeros(len(seq), dtype=np.int64)
    next_id = 1
    for u in seq:
        kids = sorted(children[u], key=lambda c: reach[c] + length[c], reverse=True)
        for i, c in enumerate(kids):
            if i == 0:
                bid[c], bord[c] = bid[u], bord[u]
            else:
                bid[c], bord[c] = next_id, bord[u] + 1
                next_id += 1
    return bid, bord


def collapse(tree: TreeGraph) -> Topology:
    """Remove degree-2 nodes: one edge per chain between branch points, tips and the root."""
    deg = tree.degree
    keep = (deg != 2) | (np.arange(len(deg)) == tree.root)
    topo_id = np.full(len(deg), -1, dtype=np.int64)
    topo_id[keep] = np.arange(int(keep.sum()))
    length = tree.edge_length
    bid, bord = branches(tree)
    edges, lengths, chains, seg_bid, seg_ord = [], [], [], [], []
    for v in np.flatnonzero(keep):
        if v == tree.root:
            continue
        chain, total, u = [], 0.0, int(v)
        while True:
            chain.append(u)
            total += length[u]
            u = int(tree.parent[u])
            if keep[u]:
                break
        edges.append((topo_id[u], topo_id[v]))
        lengths.append(total)
        chains.append(np.asarray(chain, dtype=np.int64))
        seg_bid.append(bid[v])
        seg_ord.append(bord[v])
    return Topology(tree.nodes[keep], np.flatnonzero(keep), np.asarray(edges, dtype=np.int64).reshape(-1, 2),
                    np.asarray(lengths), chains, np.asarray(seg_bid, dtype=np.int64),
                    np.asarray(seg_ord, dtype=np.int64))
