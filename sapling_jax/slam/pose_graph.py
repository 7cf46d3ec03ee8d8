"""The multi-session pose graph, optimised with open3d's global optimisation (Levenberg–Marquardt).

Nodes are keyframe poses ``T_M1_base`` of every session; edges are per-session odometry (certain)
and verified loops (uncertain: open3d's line process is the robust kernel, pruning loops whose
weight falls below ``edge_prune_threshold``). open3d's ``PoseGraphEdge(s, t, T_t_s)`` maps source
``s`` into target ``t``, information in (R, t) order; node 0 (session 1's first keyframe) is the anchor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from sapling_jax.geometry import se3_inverse, se3_log

reg = o3d.pipelines.registration


@dataclass
class Edge:
    """``T_t_s`` (source ``s`` into target ``t``) with 6×6 (R, t) information; ``loop`` edges are robust."""

    s: int
    t: int
    T_t_s: np.ndarray
    info_Rt: np.ndarray
    loop: bool


def odometry_information(T_t_s: np.ndarray, sigma_rot_rad: float, sigma_trans_m: float,
                         drift: float) -> np.ndarray:
    """(R, t) information of an odometry step: σ grows with the step (``drift`` per metre / radian)."""
    d = float(np.linalg.norm(T_t_s[:3, 3]))
    a = float(np.linalg.norm(se3_log(T_t_s)[3:]))
    s_r = sigma_rot_rad + drift * a
    s_t = sigma_trans_m + drift * d
    return np.diag([1 / s_r**2] * 3 + [1 / s_t**2] * 3)


def optimise(T_nodes: np.ndarray, edges: list[Edge], max_corr_m: float, prune: float = 0.25,
             preference_loop_closure: float = 1.0, max_iterations: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Optimised node poses (N, 4, 4) and a (len(edges),) bool mask of the edges open3d kept."""
    g = reg.PoseGraph()
    for T in T_nodes:
        g.nodes.append(reg.PoseGraphNode(np.asarray(T, np.float64)))
    for e in edges:
        g.edges.append(reg.PoseGraphEdge(e.s, e.t, e.T_t_s, e.info_Rt, e.loop))
    opt = reg.GlobalOptimizationOption(max_correspondence_distance=max_corr_m, edge_prune_threshold=prune,
                                       preference_loop_closure=preference_loop_closure, reference_node=0)
    crit = reg.GlobalOptimizationConvergenceCriteria()
    crit.max_iteration = max_iterations
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        reg.global_optimization(g, reg.GlobalOptimizationLevenbergMarquardt(), crit, opt)
    T_opt = np.stack([np.asarray(n.pose) for n in g.nodes])
    kept = {(e.source_node_id, e.target_node_id) for e in g.edges}
    return T_opt, np.array([(e.s, e.t) in kept for e in edges], bool)


def edge_residual(T_nodes: np.ndarray, e: Edge) -> tuple[float, float]:
    """(translation m, rotation rad) of ``T_t_s⁻¹ · T_t⁻¹ T_s`` — how far the nodes disagree with the edge."""
    E = se3_inverse(e.T_t_s) @ se3_inverse(T_nodes[e.t]) @ T_nodes[e.s]
    xi = se3_log(E)
    return float(np.linalg.norm(E[:3, 3])), float(np.linalg.norm(xi[3:]))
