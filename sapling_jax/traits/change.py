"""Change of one sapling between two sessions (before ``B``, after ``A``).

1. Registration ``T_B_A`` by point-to-point ICP (open3d) on the stable parts only: points within
   ``stem_radius_m`` of the stem (branch order 0 of the accurate skeleton) and ground points (label 2 or
   the lowest ``ground_band_m``), so lost branches and leaves do not pull the alignment.
2. Cloud-to-cloud distances ``d(a, B)`` and ``d(b, A)`` (nearest neighbour) after registration.
3. Skeleton matching: skeleton nodes of ``B`` farther than ``match_tol_m`` from the registered ``A``
   cloud are missing; each maximal missing subtree at least ``min_branch_m`` long is a lost branch,
   located at the node where it leaves the present part. New branches: the same from ``A`` to ``B``.
4. Trait deltas (after − before) and the Jensen–Shannon distance (base 2, in [0, 1]) of the leaf KDEs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree
from scipy.spatial.distance import jensenshannon

from sapling_jax.traits.measure import Traits
from sapling_jax.traits.topology import TreeGraph, branches


@dataclass(frozen=True)
class ChangeParams:
    stem_radius_m: float = 0.04
    ground_band_m: float = 0.03
    icp_max_distance_m: float = 0.05
    icp_iterations: int = 50
    icp_min_gain: float = 0.1
    match_tol_m: float = 0.03
    min_branch_m: float = 0.08


@dataclass
class BranchChange:
    branch_id: int  # index of the lost part
    order: int  # branch order where it starts
    base_xyz: np.ndarray  # (3,) where the branch leaves its parent (input frame of ``before``)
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

    def summary(self) -> dict:
        def rows(bs):
            return [{"branch_id": b.branch_id, "order": b.order, "base_xyz": b.base_xyz,
                     "centroid_xyz": b.centroid_xyz, "length_m": b.length_m,
                     "n_nodes": b.n_nodes} for b in bs]
        d_a, d_b = self.d_after_to_before, self.d_before_to_after
        return {"T_B_A": self.T_B_A, "icp_fitness": self.icp_fitness, "icp_rmse_m": self.icp_rmse_m,
                "n_stable_before": self.n_stable[0], "n_stable_after": self.n_stable[1],
                "c2c_after_to_before_m": {"mean": d_a.mean(), "median": np.median(d_a), "p95": np.percentile(d_a, 95)},
                "c2c_before_to_after_m": {"mean": d_b.mean(), "median": np.median(d_b), "p95": np.percentile(d_b, 95)},
                "n_lost_branches": len(self.lost), "lost_branches": rows(self.lost),
                "n_new_branches": len(self.new), "new_branches": rows(self.new),
                **self.deltas, "kde_jensen_shannon": self.kde_js}


def stable_mask(xyz: np.ndarray, traits: Traits, p: ChangeParams, labels: np.ndarray | None = None) -> np.ndarray:
    """Points on the stem (near order-0 skeleton nodes) or on the ground; ``xyz`` in the input frame."""
    tree = traits.accurate.tree
    _, order = branches(tree)
    stem = tree.nodes[order == 0] + traits.offset
    d, _ = cKDTree(stem).query(xyz, k=1, workers=-1)
    ground_z = traits.height.ground_z + traits.offset[2]
    mask = (d < p.stem_radius_m) | (xyz[:, 2] < ground_z + p.ground_band_m)
    if labels is not None:
        mask |= labels == 2
    return mask


def icp(source: np.ndarray, target: np.ndarray, p: ChangeParams, centre: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Point-to-point ICP ``T_target_source`` (open3d), computed about ``centre`` for float precision.

    A bare stem is a cylinder: rotation about its axis is unobservable and ICP drifts along it. The ICP
    result is therefore kept only where it lowers the inlier RMSE of the identity by ``min_gain``.
    """
    reg_ = o3d.pipelines.registration

    def pcd(a):
        return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(a - centre))
    src, dst = pcd(source), pcd(target)
    reg = reg_.registration_icp(src, dst, p.icp_max_distance_m, np.eye(4),
                                reg_.TransformationEstimationPointToPoint(),
                                reg_.ICPConvergenceCriteria(max_iteration=p.icp_iterations))
    still = reg_.evaluate_registration(src, dst, p.icp_max_distance_m, np.eye(4))
    if still.fitness >= reg.fitness and still.inlier_rmse * (1 - p.icp_min_gain) <= reg.inlier_rmse:
        reg = still
    T_c = np.asarray(reg.transformation)
    C = np.eye(4)
    C[:3, 3] = centre
    return C @ T_c @ np.linalg.inv(C), float(reg.fitness), float(reg.inlier_rmse)


def branch_changes(tree: TreeGraph, offset: np.ndarray, other: np.ndarray, T_other: np.ndarray,
                   p: ChangeParams) -> list[BranchChange]:
    """Maximal subtrees of ``tree`` (internal coords + ``offset``) absent from the cloud ``other``.

    A node is missing when ``other`` has no point within ``match_tol_m``; a missing node whose parent is
    present roots a lost part, which grows through missing children. Parts shorter than
    ``min_branch_m`` are noise. Branch ids are not used, so a lost leader (order 0) is found too.
    """
    nodes = tree.nodes + offset
    d, _ = cKDTree(other).query(nodes, k=1, workers=-1)
    missing = d > p.match_tol_m
    _, order = branches(tree)
    length = tree.edge_length
    part = np.full(len(nodes), -1, dtype=np.int64)
    roots = []
    for u in tree.order():
        if not missing[u]:
            continue
        par = tree.parent[u]
        if par >= 0 and part[par] >= 0:
            part[u] = part[par]
        else:
            part[u] = len(roots)
            roots.append(int(u))
    out = []
    for k, r in enumerate(roots):
        members = np.flatnonzero(part == k)
        total = float(length[members].sum())
        if total < p.min_branch_m:
            continue
        base = nodes[tree.parent[r]] if tree.parent[r] >= 0 else nodes[r]
        out.append(BranchChange(k, int(order[r]), _apply(T_other, base), _apply(T_other, nodes[members].mean(axis=0)),
                                total, len(members)))
    return out


def _apply(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    return T[:3, :3] @ x + T[:3, 3]


def kde_distance(before: Traits, after: Traits, n: int = 400) -> float:
    """Jensen–Shannon distance (base 2) of the two leaf KDEs on a common height grid."""
    pb, pa = before.profile, after.profile
    empty_b, empty_a = pb.density.sum() == 0, pa.density.sum() == 0
    if empty_b and empty_a:
        return 0.0
    if empty_b or empty_a:
        return 1.0
    z = np.linspace(0.0, max(pb.z_m[-1], pa.z_m[-1]), n)
    fb = np.interp(z, pb.z_m, pb.density, right=0.0)
    fa = np.interp(z, pa.z_m, pa.density, right=0.0)
    return float(jensenshannon(fb, fa, base=2))


def detect_change(before_xyz: np.ndarray, before: Traits, after_xyz: np.ndarray, after: Traits,
                  p: ChangeParams = ChangeParams(), before_labels=None, after_labels=None) -> Change:
    """Register ``after`` onto ``before`` on stable parts, then distances, lost/new branches, deltas."""
    sb = stable_mask(before_xyz, before, p, before_labels)
    sa = stable_mask(after_xyz, after, p, after_labels)
    T_B_A, fitness, rmse = icp(after_xyz[sa], before_xyz[sb], p, before.offset)
    after_in_B = after_xyz @ T_B_A[:3, :3].T + T_B_A[:3, 3]
    d_ab, _ = cKDTree(before_xyz).query(after_in_B, k=1, workers=-1)
    d_ba, _ = cKDTree(after_in_B).query(before_xyz, k=1, workers=-1)
    lost = branch_changes(before.accurate.tree, before.offset, after_in_B, np.eye(4), p)
    # new branches: the after skeleton (moved into B) against the before cloud
    new = branch_changes(after.accurate.tree, after.offset, _to_A(before_xyz, T_B_A), T_B_A, p)
    sb_, sa_ = before.summary(), after.summary()
    deltas = {f"delta_{k}": (sa_[k] - sb_[k]) for k in
              ("height_m", "bifurcations_deg3", "bifurcations_sum", "n_leaf", "n_wood")}
    deltas["delta_lwr"] = after.leaf_wood.lwr - before.leaf_wood.lwr
    deltas.update({"lwr_before": before.leaf_wood.lwr, "lwr_after": after.leaf_wood.lwr,
                   "height_before_m": before.height.height_m, "height_after_m": after.height.height_m})
    return Change(T_B_A, fitness, rmse, (int(sb.sum()), int(sa.sum())), d_ab, d_ba, lost, new, deltas,
                  kde_distance(before, after))


def _to_A(xyz_B: np.ndarray, T_B_A: np.ndarray) -> np.ndarray:
    T_A_B = np.linalg.inv(T_B_A)
    return xyz_B @ T_A_B[:3, :3].T + T_A_B[:3, 3]
