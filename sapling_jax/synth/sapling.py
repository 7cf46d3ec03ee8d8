"""Procedural saplings: branch graph, leaves, season variants, mesh and ground-truth traits.

An axis grows in short segments with curvature noise and tropism; laterals leave it at internodes with
a phyllotactic divergence (137.5°, or whorls for the conifer) and a branch angle, their length set by a
cone-shaped crown envelope. Radii follow the pipe model ``r(n) = r_tip · N_tips(n)^{1/e}``, ``e`` chosen
so the stem base gets ``stem_radius_m`` (≈ 1.5 cm) and twigs 1–2 mm. The graph's root lies a few cm
below the ground so the mesh meets the terrain without a gap.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .mesh import LEAF, WOOD, TriMesh, concat, frusta, perpendicular_frames, polygons

GOLDEN_ANGLE = np.deg2rad(137.50776)
ROOT_DEPTH_M = 0.03


@dataclass
class SaplingSpec:
    """What to grow. ``species`` is ``"broadleaf"`` or ``"conifer"``; lengths in metres."""

    height_m: float = 1.0
    species: str = "broadleaf"
    stem_radius_m: float = 0.015
    tip_radius_m: float = 0.0015
    max_order: int = 2
    branch_angle_deg: float = 50.0
    leaf_length_m: float = 0.06


@dataclass
class BranchGraph:
    """Tree-shaped skeleton in the sapling's local frame (base on the ground at the origin, z up).

    ``parent[i]`` is the parent node (-1 for the root), ``order`` the branching order (0 stem),
    ``axis`` the index of the axis (stem or branch) a node belongs to.
    """

    xyz: np.ndarray
    radius: np.ndarray
    parent: np.ndarray
    order: np.ndarray
    axis: np.ndarray

    def __len__(self) -> int:
        return len(self.xyz)

    @property
    def edges(self) -> np.ndarray:
        child = np.flatnonzero(self.parent >= 0)
        return np.stack([self.parent[child], child], 1)

    def degree(self) -> np.ndarray:
        deg = np.zeros(len(self), np.int64)
        e = self.edges
        np.add.at(deg, e[:, 0], 1)
        np.add.at(deg, e[:, 1], 1)
        return deg

    def subgraph(self, keep: np.ndarray) -> tuple[BranchGraph, np.ndarray]:
        """Nodes where ``keep`` (closed under parents): the graph and the old → new index map (-1 gone)."""
        new = -np.ones(len(self), np.int64)
        new[keep] = np.arange(keep.sum())
        par = self.parent[keep]
        par = np.where(par >= 0, new[np.maximum(par, 0)], -1)
        return BranchGraph(self.xyz[keep], self.radius[keep], par, self.order[keep], self.axis[keep]), new


@dataclass
class Leaves:
    """Leaf blades (broadleaf ellipses or conifer needles) attached to graph nodes by petioles.

    ``centre`` blade centre, ``ex``/``ey`` semi-axis vectors (midrib, width), ``base`` the petiole's
    start on the twig, ``node`` the attachment node, ``drop`` a uniform draw that orders leaf loss
    (a leaf is kept while ``drop < leaf_keep``, so later seasons lose a superset of leaves).
    """

    centre: np.ndarray
    ex: np.ndarray
    ey: np.ndarray
    base: np.ndarray
    node: np.ndarray
    drop: np.ndarray

    def __len__(self) -> int:
        return len(self.centre)

    def select(self, m: np.ndarray) -> Leaves:
        return Leaves(self.centre[m], self.ex[m], self.ey[m], self.base[m], self.node[m], self.drop[m])


@dataclass
class Sapling:
    """One individual: graph and leaves in the local frame, placed at ``position_W`` with heading ``yaw``."""

    id: str
    spec: SaplingSpec
    graph: BranchGraph
    leaves: Leaves
    position_W: np.ndarray
    yaw: float
    season: str = "summer"
    broken_axis: int | None = None
    meta: dict = field(default_factory=dict)

    @property
    def T_W_local(self) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        T = np.eye(4)
        T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = self.position_W
        return T


@dataclass(frozen=True)
class Season:
    """Leaf retention and whether the broken branch is gone; ``leaf_tint`` multiplies the leaf albedo."""

    name: str
    leaf_keep: float
    broken: bool
    leaf_tint: tuple[float, float, float]
    evergreen_keep: float = 1.0


SEASONS = {
    "summer": Season("summer", 1.0, False, (1.0, 1.0, 1.0)),
    "late_summer": Season("late_summer", 0.93, True, (1.05, 0.95, 0.8)),
    "autumn": Season("autumn", 0.45, True, (1.9, 1.15, 0.45)),
    "winter": Season("winter", 0.0, True, (1.0, 1.0, 1.0), evergreen_keep=0.9),
}


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation of vector ``v`` about unit ``axis``."""
    return v * np.cos(angle) + np.cross(axis, v) * np.sin(angle) + axis * (axis @ v) * (1 - np.cos(angle))


class _Grower:
    def __init__(self, spec: SaplingSpec, rng: np.random.Generator):
        self.spec, self.rng = spec, rng
        self.xyz: list[np.ndarray] = []
        self.parent: list[int] = []
        self.order: list[int] = []
        self.axis: list[int] = []
        self.n_axes = 0
        self.conifer = spec.species == "conifer"

    def node(self, p, parent, order, axis) -> int:
        self.xyz.append(np.asarray(p, np.float64))
        self.parent.append(parent)
        self.order.append(order)
        self.axis.append(axis)
        return len(self.xyz) - 1

    def grow_axis(self, start: int, direction: np.ndarray, length: float, order: int) -> None:
        spec, rng = self.spec, self.rng
        axis = self.n_axes
        self.n_axes += 1
        seg = {0: 0.035, 1: 0.025}.get(order, 0.018) * max(spec.height_m, 0.5) ** 0.5
        n_seg = max(2, int(np.ceil(length / seg)))
        seg = length / n_seg
        d = direction / np.linalg.norm(direction)
        internode = (0.07 if order == 0 else 0.05) * spec.height_m**0.5
        if self.conifer:
            internode = (0.16 if order == 0 else 0.06) * spec.height_m**0.5
        bole = 0.18 * length if order == 0 else 0.12 * length
        next_lateral = bole + rng.uniform(0, internode)
        phase = rng.uniform(0, 2 * np.pi)
        cur, s = start, 0.0
        for _ in range(n_seg):
            bend = rng.normal(0.0, 0.06 if order == 0 else 0.12, 3)
            up = np.array([0.0, 0.0, 1.0])
            tropism = 0.08 * up if order == 0 else (0.03 * up - 0.02 * s / max(length, 1e-6) * up)
            d = d + bend - (bend @ d) * d + tropism
            d /= np.linalg.norm(d)
            p = self.xyz[cur] + seg * d
            cur = self.node(p, cur, order, axis)
            s += seg
            while order < spec.max_order and s >= next_lateral and s < length - 0.5 * internode:
                rel = s / length
                n_child = rng.integers(3, 6) if (self.conifer and order == 0) else 1
                for c in range(n_child):
                    phase += 2 * np.pi / n_child if n_child > 1 else GOLDEN_ANGLE
                    self.lateral(cur, d, rel, length, order, phase + (rng.normal(0, 0.2) if c == 0 else 0.0))
                next_lateral += internode * rng.uniform(0.7, 1.3)

    def lateral(
        self, at: int, d: np.ndarray, rel: float, parent_len: float, order: int, phase: float
    ) -> None:
        spec, rng = self.spec, self.rng
        u, v = perpendicular_frames(d[None])
        side = np.cos(phase) * u[0] + np.sin(phase) * v[0]
        angle = np.deg2rad(spec.branch_angle_deg + rng.normal(0, 8) + (15 if order >= 1 else 0))
        child_dir = np.cos(angle) * d + np.sin(angle) * side
        if order == 0:  # cone-shaped envelope: long laterals low, short near the top
            envelope = (1.0 - rel) ** 0.9 * (0.45 if self.conifer else 0.55)
            length = spec.height_m * envelope * rng.uniform(0.6, 1.1)
        else:
            length = parent_len * (1.0 - rel) * rng.uniform(0.35, 0.6)
        if length < 0.04:
            return
        self.grow_axis(at, child_dir, length, order + 1)

    def graph(self) -> BranchGraph:
        xyz = np.array(self.xyz)
        parent = np.array(self.parent, np.int64)
        return BranchGraph(
            xyz,
            pipe_model_radii(parent, self.spec.stem_radius_m, self.spec.tip_radius_m),
            parent,
            np.array(self.order, np.int64),
            np.array(self.axis, np.int64),
        )


def pipe_model_radii(parent: np.ndarray, r_base: float, r_tip: float) -> np.ndarray:
    """``r(n) = r_tip · N(n)^{1/e}`` with N the number of tips at or below n; ``e`` puts r(root) = r_base.

    Nodes are topologically ordered (parents before children), so tip counts accumulate in reverse.
    """
    n = len(parent)
    is_tip = np.ones(n, bool)
    is_tip[parent[parent >= 0]] = False
    count = is_tip.astype(np.float64)
    for i in range(n - 1, 0, -1):
        count[parent[i]] += count[i] if parent[i] >= 0 else 0.0
    e = np.clip(np.log(max(count[0], 2.0)) / np.log(max(r_base / r_tip, 1.01)), 1.6, 3.5)
    return r_tip * count ** (1.0 / e)


def _leaves(g: BranchGraph, spec: SaplingSpec, rng: np.random.Generator) -> Leaves:
    """Leaves on twig nodes (order ≥ 1, and the top of the stem) beyond the inner part of each axis."""
    children = np.bincount(g.parent[g.parent >= 0], minlength=len(g))
    depth_from_tip = np.full(len(g), 1e9)
    depth_from_tip[children == 0] = 0
    for i in range(len(g) - 1, 0, -1):
        p = g.parent[i]
        step = np.linalg.norm(g.xyz[i] - g.xyz[p])
        depth_from_tip[p] = min(depth_from_tip[p], depth_from_tip[i] + step)
    top = g.xyz[:, 2].max()
    conifer = spec.species == "conifer"
    reach = np.inf if conifer else 0.35 * spec.height_m**0.7  # conifers keep needles on every shoot
    bearing = (g.order >= 1) & (depth_from_tip < reach) | (
        (g.order == 0) & (g.xyz[:, 2] > top - (0.3 if conifer else 0.12) * spec.height_m)
    )
    bearing &= g.parent >= 0
    nodes = np.flatnonzero(bearing)
    per_node = 12 if conifer else 2
    node = np.repeat(nodes, per_node)
    m = len(node)
    d = g.xyz[node] - g.xyz[g.parent[node]]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    u, v = perpendicular_frames(d)
    phi = rng.uniform(0, 2 * np.pi, m)
    side = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
    base = g.xyz[node] + g.radius[node][:, None] * side
    length = spec.leaf_length_m * rng.uniform(0.7, 1.25, m) * (0.35 if conifer else 1.0)
    width = length * (0.1 if conifer else rng.uniform(0.4, 0.6, m))
    if conifer:  # needles at ~50° to the twig, no petiole
        mid = np.cos(0.9) * d + np.sin(0.9) * side
        petiole = np.zeros(m)
    else:  # blade pointing outward and drooping, held up by a 1–2 cm petiole
        mid = side + np.array([0.0, 0.0, 0.35]) + rng.normal(0, 0.25, (m, 3))
        petiole = length * rng.uniform(0.25, 0.4, m)
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    up = np.cross(mid, np.cross(np.array([0.0, 0.0, 1.0]), mid))  # blade normal near vertical
    up += rng.normal(0, 0.35, (m, 3))
    wdir = np.cross(up, mid)
    wdir /= np.maximum(np.linalg.norm(wdir, axis=1, keepdims=True), 1e-9)
    centre = base + (petiole + 0.5 * length)[:, None] * mid
    return Leaves(centre, 0.5 * length[:, None] * mid, 0.5 * width[:, None] * wdir, base, node, rng.random(m))


def grow_sapling(
    sapling_id: str, spec: SaplingSpec, position_W: np.ndarray, rng: np.random.Generator
) -> Sapling:
    """A new individual (summer state) at ``position_W`` (its base on the ground)."""
    g = _Grower(spec, rng)
    root = g.node([0.0, 0.0, -ROOT_DEPTH_M], -1, 0, 0)
    lean = rng.normal(0, 0.06, 2)
    g.grow_axis(root, np.array([lean[0], lean[1], 1.0]), spec.height_m * 0.98 + ROOT_DEPTH_M, 0)
    graph = g.graph()
    leaves = _leaves(graph, spec, rng)
    return Sapling(
        sapling_id, spec, graph, leaves, np.asarray(position_W, np.float64), float(rng.uniform(0, 2 * np.pi))
    )


def _branch_to_break(s: Sapling) -> int:
    """The first-order axis to lose: the largest one attached in the middle third of the stem height."""
    g = s.graph
    h = g.xyz[:, 2].max()
    best, best_n = None, -1
    for a in np.unique(g.axis[g.order == 1]):
        first = np.flatnonzero(g.axis == a)[0]
        z = g.xyz[g.parent[first], 2]
        n = int((g.axis == a).sum())
        if h / 3 <= z <= 2 * h / 3 and n > best_n:
            best, best_n = int(a), n
    if best is None:
        best = int(g.axis[g.order == 1][0])
    return best


def season_variant(s: Sapling, season: str) -> Sapling:
    """The same individual in ``season``: leaves dropped by their ``drop`` order, broken branch removed.

    The broken axis loses everything past its second node (a short stub stays on the stem).
    """
    spec = SEASONS[season]
    g, leaves = s.graph, s.leaves
    broken = None
    if spec.broken and (g.order == 1).any():
        broken = _branch_to_break(s)
        gone = np.zeros(len(g), bool)
        stub = np.flatnonzero(g.axis == broken)[:2]
        for i in range(len(g)):  # topological order: a node is gone when its parent is (or it starts the cut)
            p = g.parent[i]
            gone[i] = (p >= 0 and gone[p]) or (g.axis[i] == broken and i not in stub)
        g, new = g.subgraph(~gone)
        leaves = leaves.select(new[leaves.node] >= 0)
        leaves.node = new[leaves.node]
    keep = spec.evergreen_keep if s.spec.species == "conifer" else spec.leaf_keep
    leaves = leaves.select(leaves.drop < keep)
    return replace(s, graph=g, leaves=leaves, season=season, broken_axis=broken)


BARK = np.array([0.36, 0.29, 0.22], np.float32)
LEAF_GREEN = {
    "broadleaf": np.array([0.20, 0.42, 0.10], np.float32),
    "conifer": np.array([0.10, 0.26, 0.12], np.float32),
}


def sapling_mesh(s: Sapling, instance: int, rng: np.random.Generator) -> TriMesh:
    """Triangle mesh in W: frusta along graph edges (wood) and leaf blades + petioles (leaf)."""
    g = s.graph
    e = g.edges
    sides = np.where(g.order[e[:, 1]] == 0, 8, 5)
    parts = []
    for k in np.unique(sides):
        sel = e[sides == k]
        v, t = frusta(g.xyz[sel[:, 0]], g.xyz[sel[:, 1]], g.radius[sel[:, 0]], g.radius[sel[:, 1]], int(k))
        tone = np.repeat(rng.uniform(0.8, 1.2, len(sel)), 2 * k)[:, None]
        parts.append(TriMesh(v, t, WOOD, instance, np.clip(BARK * tone, 0, 1)))
    L = s.leaves
    if len(L):
        tint = np.asarray(SEASONS[s.season].leaf_tint, np.float32)
        colour = np.clip(LEAF_GREEN[s.spec.species] * tint * rng.uniform(0.8, 1.2, (len(L), 1)), 0, 1)
        n = 4 if s.spec.species == "conifer" else 10
        v, t = polygons(L.centre, L.ex, L.ey, n)
        parts.append(TriMesh(v, t, LEAF, instance, np.repeat(colour, n, axis=0)))
        stalk = np.linalg.norm(L.centre - L.ex - L.base, axis=1) > 1e-4
        if stalk.any():
            v, t = frusta(
                L.base[stalk],
                (L.centre - L.ex)[stalk],
                np.full(stalk.sum(), 6e-4),
                np.full(stalk.sum(), 5e-4),
                3,
            )
            parts.append(TriMesh(v, t, LEAF, instance, np.repeat(colour[stalk], 6, axis=0)))
    return concat(parts).transformed(s.T_W_local)


def graph_in_W(s: Sapling) -> dict:
    """The branch graph as plain data in W: nodes (xyz, radius, order) and parent → child edges."""
    g = s.graph
    xyz = g.xyz @ s.T_W_local[:3, :3].T + s.position_W
    return {
        "frame": "W",
        "root_below_ground_m": ROOT_DEPTH_M,
        "nodes_xyz": xyz,
        "radius_m": g.radius,
        "order": g.order,
        "edges": g.edges,
    }


def sapling_traits(s: Sapling, mesh: TriMesh, cloud_labels: np.ndarray) -> dict:
    """Ground-truth traits: height of the mesh above the ground at the base, bifurcations of the graph
    (nodes of degree ≥ 3, and Σ(deg − 2) over them), point-level LWR = N_leaf / N_wood of the cloud."""
    deg = s.graph.degree()
    n_leaf, n_wood = int((cloud_labels == LEAF).sum()), int((cloud_labels == WOOD).sum())
    area = mesh.face_areas()
    return {
        "height_m": float(mesh.vertices[:, 2].max() - s.position_W[2]),
        "bifurcations_deg3": int((deg >= 3).sum()),
        "bifurcations_sum": int((deg[deg >= 3] - 2).sum()),
        "lwr": n_leaf / max(n_wood, 1),
        "n_leaf": n_leaf,
        "n_wood": n_wood,
        "n_points": int(len(cloud_labels)),
        "n_tips": int(((deg == 1) & (s.graph.parent >= 0)).sum()),
        "n_leaves": len(s.leaves),
        "stem_base_radius_m": float(s.graph.radius[0]),
        "leaf_area_m2": float(area[mesh.labels == LEAF].sum()),
        "wood_area_m2": float(area[mesh.labels == WOOD].sum()),
        "species": s.spec.species,
        "season": s.season,
        "broken_axis": s.broken_axis,
    }
