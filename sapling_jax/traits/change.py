"""Change of one sapling between two sessions (before ``B``, after ``A``).

1. Registration ``T_B_A`` by ICP (open3d) on the stable parts only: ground points (label 2 or the lowest
   ``ground_band_m``) and points within ``stem_radius_m`` of the **shared bole** — the order-0 skeleton nodes below
   the lowest branch point that the two sessions' skeletons agree on (each within ``stem_radius_m`` of the other's),
   cut at one common height — so both stable sets cover the same piece of stem, and lost branches and leaves do
   not pull the alignment. A rotation above ``icp_max_rotation_deg`` (yaw about the stem is unobservable) →
   translation only.
2. Cloud-to-cloud distances ``d(a, B)`` and ``d(b, A)`` (nearest neighbour) after registration.
3. Skeleton matching on structure, not on any point nearby: a **wood** point ``w`` of ``B`` (the traits' leaf/wood
   split) is *covered* when the registered ``A`` cloud has a point within ``ε = cover_spacings · h_A`` (``h_A``: the
   median nearest-neighbour spacing of ``A``). A skeleton node of ``B`` is missing when at least
   ``min_uncovered_fraction`` of the ``B`` wood points within ``cover_radius_m`` of it are uncovered (at least
   ``min_wood_points`` of them; fewer: no evidence, the node follows its parent). Each maximal missing subtree
   at least ``min_branch_m`` long with ``min_missing_nodes`` nodes of evidence is a lost branch, located at the node
   where it leaves the present part (``base_xyz``) and where its uncovered wood meets the present wood nearest the
   base (``break_xyz``, :func:`break_point`). New branches: the same from ``A`` to ``B``. Leaves of neighbouring
   branches that fill the space of a lost branch do not cover its bark: on the synthetic plot's s01 the late-summer
   cloud stays within 1.5 cm of the lost skeleton nodes, but covers ≤ 7 % of the lost wood (≥ 96 % of the kept wood).
4. NeRF clouds (holes, floaters, 1.5–2.5 cm off the surface, the box's ground and neighbours reconstructed anew
   each session) need more before a part is lost or new (each rule measured on the demo's NeRF pairs and on the
   truth benchmark, ``benchmarks/skeleton.py --change`` / ``--change-nerf``): the cover distance grows to
   ``noise_factor · σ`` (σ: the pair's self-consistency, :func:`pair_noise`) and a part must be at least
   ``min_branch_noise · ε`` long; skeleton nodes lower than ``ground_clear_m`` above the ground are never a
   change, and a part mostly on nodes not joined to the bole above it (:func:`sapling_nodes`: clutter, a
   neighbour, or a branch the NeRF skeleton did not join) is reported apart as *off the sapling*, undecidable; a
   new part's base must lie within ``anchor_m`` of the before session's sapling skeleton (it grows from the tree
   both hold) and its wood must touch the after tree's body (else a floater). With the sessions' cameras
   (``after_views`` / ``before_views``) a part the other session's views do not see is *not observed*
   (:func:`views_seeing`, the frustum; occlusion is not modelled).
5. Trait deltas (after − before) and the Jensen–Shannon distance (base 2, in [0, 1]) of the leaf KDEs.

Each session enters as :class:`SessionTraits` — what change needs of the traits stage's result (the accurate
tree, the ground height, the leaf profile, the ``traits.json`` record, the wood mask when known) — so traits
measured once (by the ``traits`` stage, read back with ``experiments.traits.read_traits``) are reused instead of
re-measured; :meth:`SessionTraits.from_traits` takes a freshly measured :class:`Traits`. A session without a wood
mask tests all its points (leaves then can hide a lost branch, as before).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import open3d as o3d
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree
from scipy.spatial.distance import jensenshannon

from sapling_jax.io.cameras import project
from sapling_jax.io.frames import Frames
from sapling_jax.traits.height import median_spacing
from sapling_jax.traits.measure import Traits
from sapling_jax.traits.topology import TreeGraph, branches

DELTA_KEYS = ("height_m", "bifurcations_deg3", "bifurcations_sum", "n_leaf", "n_wood", "lwr")


@dataclass
class SessionTraits:
    """One session's traits as change uses them; every coordinate in the cloud's own (input) frame."""

    tree: TreeGraph  # the accurate (pruned) skeleton tree
    ground_z: float
    profile_z_m: np.ndarray  # leaf KDE heights above the ground
    profile_density: np.ndarray
    record: dict[str, Any]  # the traits.json record; DELTA_KEYS at least
    wood: np.ndarray | None = None  # (N,) bool over the cloud's finite points: wood (not leaf, not ground)

    def __post_init__(self) -> None:
        missing = [k for k in DELTA_KEYS if k not in self.record]
        if missing:
            raise ValueError(f"the traits record has no {', '.join(missing)}")

    @classmethod
    def from_traits(cls, t: Traits) -> SessionTraits:
        tree = TreeGraph(t.accurate.tree.nodes + t.offset, t.accurate.tree.parent, t.accurate.tree.root)
        lw = t.leaf_wood
        wood = ~lw.leaf if lw.other is None else ~lw.leaf & ~lw.other
        return cls(tree, float(t.height.ground_z + t.offset[2]), t.profile.z_m, t.profile.density, t.summary(), wood)

    def wood_points(self, xyz: np.ndarray) -> np.ndarray:
        """The wood points of this session's cloud ``xyz`` (all of them when the split is unknown or empty)."""
        if self.wood is None:
            return xyz
        if len(self.wood) != len(xyz):
            raise ValueError(f"the wood mask has {len(self.wood)} entries, the cloud {len(xyz)} points")
        return xyz[self.wood] if self.wood.any() else xyz


def as_session(t: Traits | SessionTraits) -> SessionTraits:
    return t if isinstance(t, SessionTraits) else SessionTraits.from_traits(t)


@dataclass(frozen=True)
class ChangeParams:
    stem_radius_m: float = 0.04
    ground_band_m: float = 0.03
    icp_max_distance_m: float = 0.05
    icp_iterations: int = 50
    icp_min_gain: float = 0.1
    icp_max_rotation_deg: float = 1.0
    cover_spacings: float = 3.0
    cover_radius_m: float = 0.03
    min_wood_points: int = 5
    min_uncovered_fraction: float = 0.5
    min_missing_nodes: int = 2
    min_branch_m: float = 0.08
    ground_clear_m: float = 0.1
    sapling_component: bool = True
    noise_factor: float = 2.0
    anchor_m: float = 0.1
    min_branch_noise: float = 4.0
    drop_new_floaters: bool = True
    min_views: int = 2
    view_max_range_m: float = 5.0
    min_observed_fraction: float = 0.5

    def __post_init__(self) -> None:
        bad = [f"{k} must be > 0, got {getattr(self, k)}" for k in
               ("stem_radius_m", "icp_max_distance_m", "icp_iterations", "cover_spacings", "cover_radius_m",
                "min_wood_points", "min_missing_nodes", "min_views", "view_max_range_m") if not getattr(self, k) > 0]
        bad += [f"{k} must be >= 0, got {getattr(self, k)}" for k in
                ("ground_band_m", "icp_min_gain", "icp_max_rotation_deg", "min_branch_m", "ground_clear_m",
                 "noise_factor", "anchor_m", "min_branch_noise") if not getattr(self, k) >= 0]
        for k in ("min_uncovered_fraction", "min_observed_fraction"):
            if not 0.0 < getattr(self, k) <= 1.0:
                bad.append(f"{k} must be in (0, 1], got {getattr(self, k)}")
        if bad:
            raise ValueError("change." + "; change.".join(bad))


@dataclass
class BranchChange:
    branch_id: int  # index of the lost part
    order: int  # branch order where it starts
    base_xyz: np.ndarray  # (3,) skeleton node where the part leaves the present part (input frame of ``before``)
    break_xyz: np.ndarray  # (3,) where its lost wood meets the present wood (see :func:`break_point`)
    centroid_xyz: np.ndarray  # (3,)
    length_m: float
    n_nodes: int


@dataclass
class Change:
    T_B_A: np.ndarray  # 4x4: maps ``after`` points into the ``before`` frame
    icp_fitness: float
    icp_rmse_m: float
    n_stable: tuple[int, int]
    d_after_to_before: np.ndarray  # (N_A,)
    d_before_to_after: np.ndarray  # (N_B,)
    lost: list[BranchChange]
    new: list[BranchChange]
    deltas: dict[str, float]
    kde_js: float
    lost_not_observed: list[BranchChange] = field(default_factory=list)  # the after cameras do not see them
    new_not_observed: list[BranchChange] = field(default_factory=list)  # the before cameras did not see them
    lost_off_sapling: list[BranchChange] = field(default_factory=list)  # not on the bole-joined skeleton
    new_off_sapling: list[BranchChange] = field(default_factory=list)
    n_new_floaters: int = 0  # new parts dropped as floaters (apart from the after tree's body)
    n_new_unanchored: int = 0  # new parts dropped: base off the before session's sapling skeleton
    views: tuple[bool, bool] = (False, False)  # (after, before) cameras given
    noise_m: float = 0.0  # σ of :func:`pair_noise`
    cover_m: tuple[float, float] = (0.0, 0.0)  # the cover distance ε of the lost and the new direction

    def summary(self) -> dict:
        def rows(bs):
            return [{"branch_id": b.branch_id, "order": b.order, "base_xyz": b.base_xyz, "break_xyz": b.break_xyz,
                     "centroid_xyz": b.centroid_xyz, "length_m": b.length_m,
                     "n_nodes": b.n_nodes} for b in bs]
        d_a, d_b = self.d_after_to_before, self.d_before_to_after
        return {"T_B_A": self.T_B_A, "icp_fitness": self.icp_fitness, "icp_rmse_m": self.icp_rmse_m,
                "n_stable_before": self.n_stable[0], "n_stable_after": self.n_stable[1],
                "c2c_after_to_before_m": {"mean": d_a.mean(), "median": np.median(d_a), "p95": np.percentile(d_a, 95)},
                "c2c_before_to_after_m": {"mean": d_b.mean(), "median": np.median(d_b), "p95": np.percentile(d_b, 95)},
                "n_lost_branches": len(self.lost), "lost_branches": rows(self.lost),
                "n_new_branches": len(self.new), "new_branches": rows(self.new),
                "after_views": self.views[0], "before_views": self.views[1], "pair_noise_m": self.noise_m,
                "cover_distance_m": {"lost": self.cover_m[0], "new": self.cover_m[1]},
                "n_lost_not_observed": len(self.lost_not_observed), "lost_not_observed": rows(self.lost_not_observed),
                "n_new_not_observed": len(self.new_not_observed), "new_not_observed": rows(self.new_not_observed),
                "n_lost_off_sapling": len(self.lost_off_sapling), "lost_off_sapling": rows(self.lost_off_sapling),
                "n_new_off_sapling": len(self.new_off_sapling), "new_off_sapling": rows(self.new_off_sapling),
                "n_new_floaters": self.n_new_floaters, "n_new_unanchored": self.n_new_unanchored,
                **self.deltas, "kde_jensen_shannon": self.kde_js}


def bole_nodes(traits: SessionTraits, p: ChangeParams) -> np.ndarray:
    """(K, 3) order-0 skeleton nodes below the stem's lowest branch point (all of the stem when it has none)."""
    tree = traits.tree
    _, order = branches(tree)
    stem = order == 0
    z = tree.nodes[:, 2]
    forks = stem & (tree.degree >= 3) & (z > traits.ground_z + 2 * p.ground_band_m)  # not the ground's star
    return tree.nodes[stem & (z <= z[forks].min())] if forks.any() else tree.nodes[stem]


def shared_bole(before: SessionTraits, after: SessionTraits, p: ChangeParams
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """The bole both skeletons agree on: each session's bole nodes within ``stem_radius_m`` of the other's, and
    the common top height (the lower of the two tops). A broken branch moves the lowest branch point, and a
    skeleton's longest path may leave the stem along a side branch (synthetic plot s02, late summer, from 0.36 m):
    stable sets of different extent slid a translation-only fit 2.7 cm along the stem. Sessions too far apart
    to agree keep their own boles."""
    nb, na = bole_nodes(before, p), bole_nodes(after, p)
    kb = cKDTree(na).query(nb, k=1)[0] < p.stem_radius_m
    ka = cKDTree(nb).query(na, k=1)[0] < p.stem_radius_m
    if kb.any() and ka.any():
        nb, na = nb[kb], na[ka]
    return nb, na, float(min(nb[:, 2].max(), na[:, 2].max()))


def stable_mask(xyz: np.ndarray, bole: np.ndarray, top_z: float, ground_z: float, p: ChangeParams,
                labels: np.ndarray | None = None) -> np.ndarray:
    """Points within ``stem_radius_m`` of the ``bole`` nodes up to ``top_z``, or on the ground; ``xyz`` in the
    input frame. Higher up the stem runs through the crown, whose leaves change between sessions (summer → late
    summer moved a translation-only fit 4.8 cm off on the synthetic demo's s02)."""
    d, _ = cKDTree(bole).query(xyz, k=1, workers=-1)
    mask = ((d < p.stem_radius_m) & (xyz[:, 2] <= top_z)) | (xyz[:, 2] < ground_z + p.ground_band_m)
    if labels is not None:
        mask |= labels == 2
    return mask


def icp(source: np.ndarray, target: np.ndarray, p: ChangeParams, centre: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Point-to-point ICP ``T_target_source`` (open3d), computed about ``centre`` for float precision.

    A stem is a vertical cylinder and the ground a plane: the yaw about the stem is unobservable and ICP
    drifts along it (24° on the synthetic demo's s02 summer → late summer, which turned every branch into a
    lost and a new one). Sessions share the plot map's frame, so a rotation above ``icp_max_rotation_deg``
    is drift: the fit falls back to a translation-only ICP (at 5° a 4.7° yaw of the synthetic plot's s06 passed and
    moved its crown 7 cm). The result is kept only where it lowers the inlier RMSE of the identity by ``min_gain``.
    """
    reg_ = o3d.pipelines.registration

    def pcd(a):
        return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(a - centre))
    src, dst = pcd(source), pcd(target)
    reg = reg_.registration_icp(src, dst, p.icp_max_distance_m, np.eye(4),
                                reg_.TransformationEstimationPointToPoint(),
                                reg_.ICPConvergenceCriteria(max_iteration=p.icp_iterations))
    if rotation_deg(np.asarray(reg.transformation)) > p.icp_max_rotation_deg:
        T = np.eye(4)
        T[:3, 3] = translation_icp(source - centre, target - centre, p.icp_max_distance_m, p.icp_iterations)
        reg = reg_.evaluate_registration(src, dst, p.icp_max_distance_m, T)
        reg.transformation = T
    still = reg_.evaluate_registration(src, dst, p.icp_max_distance_m, np.eye(4))
    if still.fitness >= reg.fitness and still.inlier_rmse * (1 - p.icp_min_gain) <= reg.inlier_rmse:
        reg = still
    T_c = np.asarray(reg.transformation)
    C = np.eye(4)
    C[:3, 3] = centre
    return C @ T_c @ np.linalg.inv(C), float(reg.fitness), float(reg.inlier_rmse)


def rotation_deg(T: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1.0, 1.0))))


def translation_icp(source: np.ndarray, target: np.ndarray, max_distance: float, iterations: int) -> np.ndarray:
    """``t`` minimising Σ ||s + t − nn(s + t)||² over pairs closer than ``max_distance`` (rotation fixed)."""
    tree = cKDTree(target)
    t = np.zeros(3)
    for _ in range(iterations):
        d, j = tree.query(source + t, distance_upper_bound=max_distance, workers=-1)
        ok = np.isfinite(d)
        if ok.sum() < 3:
            break
        step = (target[j[ok]] - source[ok] - t).mean(axis=0)
        t += step
        if np.linalg.norm(step) < 1e-7:
            break
    return t


def missing_nodes(tree: TreeGraph, wood: np.ndarray, other: np.ndarray, p: ChangeParams, eps: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray, list]:
    """(K,) per skeleton node: 1 missing, 0 present, −1 no evidence; (W,) uncovered wood; each node's wood indices.

    A wood point ``w`` of ``tree``'s session is uncovered when ``other`` has no point within
    ``ε = cover_spacings · h`` (``h``: ``other``'s median spacing, so resampling is not change). A node is missing
    when at least ``min_uncovered_fraction`` of the ≥ ``min_wood_points`` wood points within ``cover_radius_m``
    are uncovered: the ball reaches the bark of a leafy branch, whose skeleton runs 1–4 cm off it. ``eps`` given:
    the cover distance (:func:`cover_distance`)."""
    eps = p.cover_spacings * median_spacing(other) if eps is None else eps
    d, _ = cKDTree(other).query(wood, k=1, workers=-1)
    uncovered = (d > eps).astype(np.float64)
    near = cKDTree(wood).query_ball_point(tree.nodes, p.cover_radius_m, workers=-1)
    n = np.array([len(i) for i in near])
    n_un = np.array([uncovered[i].sum() if i else 0.0 for i in near])
    state = (n_un >= p.min_uncovered_fraction * n).astype(np.int64)
    state[n < p.min_wood_points] = -1
    return state, uncovered > 0, near


def wood_pieces(wood: np.ndarray, link_m: float) -> tuple[int, np.ndarray]:
    """Connected pieces of the points ``wood`` (links shorter than ``link_m``): count and (W,) labels."""
    pairs = cKDTree(wood).query_pairs(link_m, output_type="ndarray")
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(wood), len(wood)))
    return connected_components(graph, directed=False)


@dataclass
class WoodBody:
    """The covered wood of the largest connected piece (the tree that is still there, without the few lost-branch
    points a neighbour's leaf happens to cover), its geodesic distance from its lowest point along the link graph,
    and the uncovered wood's connected pieces (a lost branch is one piece however the skeleton splits it)."""

    index: np.ndarray  # (P,) indices into the session's wood points
    geodesic_m: np.ndarray  # (P,)
    lost_piece: np.ndarray  # (W,) piece label of each uncovered wood point, -1 for covered ones
    link_m: float


def wood_body(wood: np.ndarray, uncovered: np.ndarray, link_spacings: float = 6.0) -> WoodBody:
    """:class:`WoodBody` of one session's wood, links ``link_spacings`` × its median spacing (6: ~2 cm on truth clouds,
    where 3 left the predicted wood in hundreds of pieces)."""
    link = link_spacings * median_spacing(wood)
    lost_piece = np.full(len(wood), -1, dtype=np.int64)
    if uncovered.any():
        lost_piece[uncovered] = wood_pieces(wood[uncovered], link)[1]
    covered = np.flatnonzero(~uncovered)
    if len(covered) < 2:
        return WoodBody(covered, np.zeros(len(covered)), lost_piece, link)
    _, label = wood_pieces(wood[covered], link)
    body = covered[label == np.bincount(label).argmax()]
    pts = wood[body]
    pairs = cKDTree(pts).query_pairs(link, output_type="ndarray")
    w = np.linalg.norm(pts[pairs[:, 0]] - pts[pairs[:, 1]], axis=1)
    graph = sp.coo_matrix((np.maximum(w, 1e-9), (pairs[:, 0], pairs[:, 1])), shape=(len(pts), len(pts)))
    geo = dijkstra(graph, directed=False, indices=int(np.argmin(pts[:, 2])))
    return WoodBody(body, geo, lost_piece, link)


def break_point(wood: np.ndarray, lost_wood: np.ndarray, body: WoodBody, fallback: np.ndarray) -> np.ndarray:
    """Where a lost part broke off: of the present body's points within a link of the lost wood's pieces, the one
    nearest the base along the body — independent of where the skeleton joins the part to the tree (its MST wires a
    leafy branch through its leaves, up to 39 cm from the junction on the synthetic plot's s06)."""
    pieces = np.unique(body.lost_piece[lost_wood])
    pieces = pieces[pieces >= 0]
    if len(pieces) == 0 or len(body.index) == 0:
        return fallback
    lost = wood[np.isin(body.lost_piece, pieces)]
    d, _ = cKDTree(lost).query(wood[body.index], k=1, distance_upper_bound=body.link_m, workers=-1)
    touch = np.flatnonzero(np.isfinite(d))
    if len(touch) == 0:  # the piece lies apart from the body: its point nearest to it
        d, j = cKDTree(wood[body.index]).query(lost, k=1, workers=-1)
        return wood[body.index[j[np.argmin(d)]]]
    return wood[body.index[touch[np.argmin(body.geodesic_m[touch])]]]


@dataclass
class Parts:
    """One direction's changed parts: ``found`` (lost, or new), ``not_observed`` (the other session's views do not
    see them: undecidable, not lost), ``off_sapling`` (mostly on skeleton nodes not joined to the bole: a
    neighbour, clutter, or a branch the NeRF skeleton did not join — undecidable) and how many were dropped as
    ``floaters`` (apart from the tree's body) or ``unanchored`` (base off the other session's sapling skeleton)."""

    found: list[BranchChange]
    not_observed: list[BranchChange]
    off_sapling: list[BranchChange] = field(default_factory=list)
    n_floaters: int = 0
    n_unanchored: int = 0


def branch_changes(tree: TreeGraph, wood: np.ndarray, other: np.ndarray, T_other: np.ndarray,
                   p: ChangeParams, eps: float | None = None, observed: np.ndarray | None = None,
                   node_class: np.ndarray | None = None, drop_floaters: bool = False,
                   anchor: np.ndarray | None = None) -> Parts:
    """Maximal subtrees of ``tree`` whose wood ``wood`` (its session's wood points) the cloud ``other`` does not
    cover (all in one frame; ``T_other`` maps the locations reported into the output frame).

    A missing node (:func:`missing_nodes`) whose parent is present roots a lost part, which grows through
    missing children and through children without evidence (leaf-only twigs of a lost branch); a node without
    evidence never roots one. Parts shorter than ``max(min_branch_m, min_branch_noise · eps)`` or with fewer than
    ``min_missing_nodes`` missing nodes are noise. With ``drop_floaters`` a part whose uncovered wood does not touch
    the present body (:class:`WoodBody`) within a link is a floater, not a branch (for new parts only: a lost
    branch's wood may end a gap short of its stub, the synthetic plot's s01). ``observed`` (K,) bool: the
    nodes the other session's cameras see; a part with fewer than ``min_observed_fraction`` of its nodes seen is
    *not observed*. ``anchor`` (M, 3): the other session's sapling skeleton; with ``anchor_m`` a part whose base
    lies further from it is not a branch of the tree both sessions hold. ``node_class`` (K,) (:func:`sapling_nodes`):
    ground nodes are never part of a change; a part mostly off the sapling is reported apart (``off_sapling``).
    Branch ids are not used, so a lost leader (order 0) is found too.
    """
    nodes = tree.nodes
    eps = p.cover_spacings * median_spacing(other) if eps is None else eps
    state, uncovered, near = missing_nodes(tree, wood, other, p, eps)
    body = wood_body(wood, uncovered)
    _, order = branches(tree)
    length = tree.edge_length
    part = np.full(len(nodes), -1, dtype=np.int64)
    roots = []
    if node_class is not None:
        state = np.where(node_class == GROUND, -2, state)
    for u in tree.order():
        par = tree.parent[u]
        inside = par >= 0 and part[par] >= 0
        if state[u] == -2:
            continue
        if state[u] == 1 or (state[u] == -1 and inside):
            if inside:
                part[u] = part[par]
            else:
                part[u] = len(roots)
                roots.append(int(u))
    out = Parts([], [])
    anchor_tree = cKDTree(anchor) if anchor is not None and len(anchor) and p.anchor_m > 0 else None
    min_len = max(p.min_branch_m, p.min_branch_noise * eps)
    for k, r in enumerate(roots):
        members = np.flatnonzero(part == k)
        total = float(length[members].sum())
        if total < min_len or int((state[members] == 1).sum()) < p.min_missing_nodes:
            continue
        base = nodes[tree.parent[r]] if tree.parent[r] >= 0 else nodes[r]
        if anchor_tree is not None and anchor_tree.query(base, k=1)[0] > p.anchor_m:
            out.n_unanchored += 1
            continue
        lost_wood = np.unique(np.concatenate([np.asarray(near[u], dtype=np.int64) for u in members]))
        if drop_floaters and not touches_body(wood, lost_wood, body):
            out.n_floaters += 1
            continue
        brk = break_point(wood, lost_wood, body, base)
        change = BranchChange(k, int(order[r]), _apply(T_other, base), _apply(T_other, brk),
                              _apply(T_other, nodes[members].mean(axis=0)), total, len(members))
        if node_class is not None and (node_class[members] == OFF_SAPLING).mean() >= 0.5:
            out.off_sapling.append(change)
        elif observed is None or observed[members].mean() >= p.min_observed_fraction:
            out.found.append(change)
        else:
            out.not_observed.append(change)
    return out


GROUND, OFF_SAPLING, SAPLING = 0, 1, 2


def sapling_nodes(tree: TreeGraph, ground_z: float, bole: np.ndarray, clear_m: float, component: bool = True
                  ) -> np.ndarray:
    """(K,) class of each skeleton node: ``GROUND`` (lower than ``ground_z + clear_m``), ``SAPLING`` (higher and,
    with ``component``, joined by such nodes' edges to the ``bole`` where it leaves the ground), else
    ``OFF_SAPLING``. A skeleton of a NeRF cloud also runs over the ground,
    litter and neighbouring plants in the box, which are reconstructed differently in every session (the
    demo's s02: 10 of 16 changed parts within 0.1 m of the ground or 0.5–0.9 m off a 0.46 m crown)."""
    z = tree.nodes[:, 2]
    up = z >= ground_z + clear_m
    if not component or not up.any() or len(bole) == 0:
        return np.where(up, SAPLING, GROUND)
    child = np.flatnonzero(up & (tree.parent >= 0))
    child = child[up[tree.parent[child]]]
    k = len(z)
    graph = sp.coo_matrix((np.ones(len(child)), (child, tree.parent[child])), shape=(k, k))
    _, label = connected_components(graph, directed=False)
    ref = bole[bole[:, 2] >= ground_z + clear_m]
    ref = ref if len(ref) else bole[[np.argmax(bole[:, 2])]]
    cand = np.flatnonzero(up)
    seed = cand[np.argmin(cKDTree(ref).query(tree.nodes[cand], k=1)[0])]
    return np.where(up, np.where(label == label[seed], SAPLING, OFF_SAPLING), GROUND)


def touches_body(wood: np.ndarray, lost_wood: np.ndarray, body: WoodBody) -> bool:
    """Whether the uncovered wood pieces of a part come within a link of the present body (a branch grows from,
    and breaks off, the tree; a floater of the NeRF's density sits apart from it)."""
    pieces = np.unique(body.lost_piece[lost_wood])
    pieces = pieces[pieces >= 0]
    if len(pieces) == 0 or len(body.index) == 0:
        return False
    d, _ = cKDTree(wood[body.index]).query(wood[np.isin(body.lost_piece, pieces)], k=1,
                                           distance_upper_bound=body.link_m, workers=-1)
    return bool(np.isfinite(d).any())


def views_seeing(xyz: np.ndarray, views: Frames, max_range_m: float) -> np.ndarray:
    """(N,) how many of the cameras ``views`` see each point ``xyz`` (the views' frame, offset included): in front,
    within ``max_range_m`` and projecting inside the image (:func:`~sapling_jax.io.cameras.project`, distortion
    included; the frustum, not occlusion)."""
    seen = np.zeros(len(xyz), dtype=np.int64)
    local = np.asarray(xyz, float) - views.offset
    for T, cam in zip(views.T_frame_cam, views.cameras):
        uv, z = project(local, cam, T)
        near = np.linalg.norm(local - T[:3, 3], axis=1) < max_range_m
        seen += ((z > 0) & near & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0)
                 & (uv[:, 1] < cam.height))
    return seen


def cover_distance(other: np.ndarray, p: ChangeParams, noise_m: float) -> float:
    """``ε = max(cover_spacings · h, noise_factor · σ)``: ``h`` the median spacing of ``other``, ``σ`` the two
    clouds' self-consistency (:func:`pair_noise`)."""
    return max(p.cover_spacings * median_spacing(other), p.noise_factor * noise_m)


def pair_noise(d_ab: np.ndarray, d_ba: np.ndarray) -> float:
    """``σ``: the smaller of the two median cloud-to-cloud distances after registration — where most of a sapling is
    unchanged, what two reconstructions of one surface disagree by. Truth clouds 3.3–4.0 mm (their spacing); the
    demo's NeRF pairs 17–31 mm (each 1.5–2.5 cm off the surface), so three voxels (1.5–3 cm) read noise as loss.
    (The ICP inlier RMSE measures the same on the stem but is 0 where the stable sets miss each other.)"""
    return float(min(np.median(d_ab), np.median(d_ba))) if len(d_ab) and len(d_ba) else 0.0


def _apply(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    return T[:3, :3] @ x + T[:3, 3]


def kde_distance(before: Traits | SessionTraits, after: Traits | SessionTraits, n: int = 400) -> float:
    """Jensen–Shannon distance (base 2) of the two leaf KDEs on a common height grid."""
    before, after = as_session(before), as_session(after)
    zb, db = np.asarray(before.profile_z_m, float), np.asarray(before.profile_density, float)
    za, da = np.asarray(after.profile_z_m, float), np.asarray(after.profile_density, float)
    empty_b, empty_a = db.sum() == 0, da.sum() == 0
    if empty_b and empty_a:
        return 0.0
    if empty_b or empty_a:
        return 1.0
    z = np.linspace(0.0, max(zb[-1], za[-1]), n)
    fb = np.interp(z, zb, db, right=0.0)
    fa = np.interp(z, za, da, right=0.0)
    return float(jensenshannon(fb, fa, base=2))


def detect_change(before_xyz: np.ndarray, before: Traits | SessionTraits, after_xyz: np.ndarray,
                  after: Traits | SessionTraits, p: ChangeParams = ChangeParams(), before_labels=None,
                  after_labels=None, before_views: Frames | None = None, after_views: Frames | None = None) -> Change:
    """Register ``after`` onto ``before`` on stable parts, then distances, lost/new branches, deltas.

    ``before``/``after``: the traits of the clouds ``before_xyz``/``after_xyz`` (the same finite points the
    traits were measured on), measured now (:class:`Traits`) or read back (:class:`SessionTraits`).
    ``after_views``/``before_views``: the sessions' cameras (each in its own cloud's frame); a before branch the
    after cameras do not see is *not observed*, not lost (and a new one the before cameras did not see)."""
    before, after = as_session(before), as_session(after)
    bole_b, bole_a, top_z = shared_bole(before, after, p)
    sb = stable_mask(before_xyz, bole_b, top_z, before.ground_z, p, before_labels)
    sa = stable_mask(after_xyz, bole_a, top_z, after.ground_z, p, after_labels)
    T_B_A, fitness, rmse = icp(after_xyz[sa], before_xyz[sb], p, before_xyz.mean(axis=0))
    after_in_B = _apply_rows(T_B_A, after_xyz)
    before_in_A = _to_A(before_xyz, T_B_A)
    d_ab, _ = cKDTree(before_xyz).query(after_in_B, k=1, workers=-1)
    d_ba, _ = cKDTree(after_in_B).query(before_xyz, k=1, workers=-1)
    seen_b = seen_a = None
    if after_views is not None:  # the before skeleton moved into A, where the after cameras are
        seen_b = views_seeing(_to_A(before.tree.nodes, T_B_A), after_views, p.view_max_range_m) >= p.min_views
    if before_views is not None:
        seen_a = views_seeing(_apply_rows(T_B_A, after.tree.nodes), before_views, p.view_max_range_m) >= p.min_views
    on_b = on_a = None
    if p.ground_clear_m > 0:
        on_b = sapling_nodes(before.tree, before.ground_z, bole_b, p.ground_clear_m, p.sapling_component)
        on_a = sapling_nodes(after.tree, after.ground_z, bole_a, p.ground_clear_m, p.sapling_component)
    sigma = pair_noise(d_ab, d_ba)
    eps = cover_distance(after_in_B, p, sigma), cover_distance(before_in_A, p, sigma)
    # no anchor for lost parts: a lost branch's base is a before node, which the after skeleton may pass 10+ cm off
    # (demo world s02, late summer: 0 % of the branch's wood covered, dropped at 5 and 10 cm)
    lost = branch_changes(before.tree, before.wood_points(before_xyz), after_in_B, np.eye(4), p, eps[0], seen_b, on_b)
    # new branches: the after skeleton and wood against the before cloud moved into A, located in B; a new branch
    # grows from the tree the before session holds
    new = branch_changes(after.tree, after.wood_points(after_xyz), before_in_A, T_B_A, p, eps[1], seen_a, on_a,
                         p.drop_new_floaters,
                         anchor=_to_A(before.tree.nodes[_or_all(on_b, before.tree)], T_B_A))
    rb, ra = before.record, after.record
    deltas = {f"delta_{k}": ra[k] - rb[k] for k in DELTA_KEYS}
    deltas.update({"lwr_before": rb["lwr"], "lwr_after": ra["lwr"],
                   "height_before_m": rb["height_m"], "height_after_m": ra["height_m"]})
    return Change(T_B_A, fitness, rmse, (int(sb.sum()), int(sa.sum())), d_ab, d_ba, lost.found, new.found, deltas,
                  kde_distance(before, after), lost_not_observed=lost.not_observed, new_not_observed=new.not_observed,
                  lost_off_sapling=lost.off_sapling, new_off_sapling=new.off_sapling,
                  n_new_floaters=new.n_floaters, n_new_unanchored=new.n_unanchored,
                  views=(after_views is not None, before_views is not None), noise_m=sigma, cover_m=eps)


def _or_all(node_class: np.ndarray | None, tree: TreeGraph) -> np.ndarray:
    return np.ones(len(tree.nodes), bool) if node_class is None else node_class == SAPLING


def _apply_rows(T: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    return xyz @ T[:3, :3].T + T[:3, 3]


def _to_A(xyz_B: np.ndarray, T_B_A: np.ndarray) -> np.ndarray:
    T_A_B = np.linalg.inv(T_B_A)
    return xyz_B @ T_A_B[:3, :3].T + T_A_B[:3, 3]
