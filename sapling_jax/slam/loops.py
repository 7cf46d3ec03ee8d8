"""Loop closures between keyframes: Scan Context candidates, ICP verification, consistency checks.

A candidate pair (query ``s``, match ``t``) becomes a loop ``T_t_s`` when registration passes the
gates (open3d fitness ≥ ``min_fitness``, inlier RMSE ≤ ``max_rmse_m``). Loops are then checked
against each other: within a session against the session's own odometry (``T_t⁻¹ T_s``), and
between sessions ``k`` and ``m`` by pairwise consistency of their frame hypotheses
``H = T_Mm_t · T_t_s · T_Mk_s⁻¹`` (a maximum clique, as PCM), with a tolerance that grows with
the distance between the loops (odometry drift).

Verification is the expensive step, so :func:`verify_spread` verifies few loops, spread along each walk:
place recognition only bootstraps a session pair; once two loops agree on the pair's frames, the
frame hypothesis (or, within a session, the odometry) proposes the candidates and their ICP starts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import networkx as nx
import numpy as np

from sapling_jax.geometry import se3_inverse, so3_angle

from .registration import Prepared, RegistrationConfig, register
from .scan_context import ScanContextDatabase, levelling, shift_to_yaw


@dataclass
class LoopConfig:
    """Loop search and gates. ``query_stride``: every n-th keyframe queries the database.

    ``max_loops_per_pair`` / ``min_loop_spacing_m``: per session pair, verification stops after this many
    accepted loops (``None``: no cap) and skips candidates whose query keyframe lies within
    ``max(min_loop_spacing_m, walk length / max_loops_per_pair)`` of an accepted loop's query (a pose graph
    needs loops spread along the whole walk, not one per keyframe). ``proximity_m``:
    once odometry (or a verified frame hypothesis) predicts where a keyframe lies in the other session,
    its nearest keyframe within this distance is a candidate (place recognition only bootstraps);
    ``intra_proximity_m`` the same within one session (larger: the LiDAR sees the adjacent lawnmower row,
    10 m away, and a loop across rows bounds the drift that rows share).
    """

    query_stride: int = 1
    intra_session: bool = True
    exclusion_s: float = 30.0
    min_fitness: float = 0.5
    max_rmse_m: float = 0.15
    use_global: bool = True
    consistency_m: float = 0.5
    consistency_deg: float = 3.0
    drift_per_m: float = 0.02
    drift_deg_per_m: float = 0.1
    min_cross_loops: int = 2
    max_candidates_per_pair: int = 50
    intra_max_dist_m: float = 10.0
    max_loops_per_pair: int | None = 30
    min_loop_spacing_m: float = 5.0
    proximity_m: float = 8.0
    intra_proximity_m: float = 15.0


@dataclass
class Loop:
    """A loop edge candidate and its verdict.

    ``s``/``t`` are global node indices (source = query, target = match); ``T_t_s`` maps source into target;
    ``yaw_rad`` is the Scan Context yaw of the query's levelled frame in the match's (a start for registration).
    """

    s: int
    t: int
    sc_distance: float
    yaw_rad: float = 0.0
    T_t_s: np.ndarray | None = None
    fitness: float = 0.0
    rmse_m: float = float("nan")
    information: np.ndarray | None = None
    accepted: bool = False
    reason: str = ""


def find_candidates(desc: np.ndarray, session: np.ndarray, t_ns: np.ndarray, sc_threshold: float,
                    dbs: dict[int, ScanContextDatabase], offsets: dict[int, int], cfg: LoopConfig,
                    T_local: np.ndarray | None = None) -> list[Loop]:
    """Best Scan Context match below ``sc_threshold`` per query keyframe and earlier (or own) session.

    Queries of session ``k`` search the databases of sessions ``m < k`` and, if ``intra_session``,
    session ``k`` itself outside ``± exclusion_s`` and (given ``T_local``) within ``intra_max_dist_m`` by
    its own odometry. Per session pair only the ``max_candidates_per_pair`` lowest-distance
    candidates are kept (verification is the expensive step).
    """
    per_pair: dict[tuple[int, int], list[Loop]] = {}
    for q in range(0, len(desc), cfg.query_stride):
        k = int(session[q])
        for m in sorted(dbs):
            if m > k or (m == k and not cfg.intra_session):
                continue
            exclude = None
            if m == k:
                idx = offsets[m] + np.arange(len(dbs[m].desc))
                exclude = np.abs(t_ns[idx] - t_ns[q]) < cfg.exclusion_s * 1e9
                if T_local is not None:
                    exclude |= np.linalg.norm(T_local[idx, :3, 3] - T_local[q, :3, 3], axis=1) > cfg.intra_max_dist_m
                if exclude.all():
                    continue
            hits = dbs[m].query(desc[q], exclude)
            if not hits or hits[0][1] > sc_threshold:
                continue
            i, d, shift = hits[0]
            loop = Loop(q, offsets[m] + i, d, shift_to_yaw(shift, desc.shape[2]))
            per_pair.setdefault((k, m), []).append(loop)
    out: list[Loop] = []
    for lps in per_pair.values():
        out += sorted(lps, key=lambda lp: lp.sc_distance)[: cfg.max_candidates_per_pair]
    return sorted(out, key=lambda lp: (lp.s, lp.t))


def yaw_start(loop: Loop, T_local: np.ndarray | None = None) -> np.ndarray:
    """``T_t_s`` guess from the Scan Context yaw ψ: ``R_t_s = R_L_t⁻¹ Rz(ψ) R_L_s`` with the levelling rotations
    of both keyframes (no translation; without ``T_local`` the descriptors were not levelled)."""
    c, s = np.cos(loop.yaw_rad), np.sin(loop.yaw_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    if T_local is not None:
        T[:3, :3] = levelling(T_local[loop.t]).T @ T[:3, :3] @ levelling(T_local[loop.s])
    return T


def predicted(loop: Loop, T_local: np.ndarray, H: np.ndarray | None = None) -> np.ndarray:
    """``T_t_s`` predicted by odometry: ``T_t⁻¹ · H · T_s`` with ``H = T_Mm_Mk`` the source session's frame in
    the target's (identity within one session)."""
    H = np.eye(4) if H is None else H
    return se3_inverse(T_local[loop.t]) @ H @ T_local[loop.s]


def verify(loop: Loop, prepared: dict[int, Prepared], reg_cfg: RegistrationConfig, cfg: LoopConfig,
           init: np.ndarray | None = None, use_global: bool | None = None) -> Loop:
    """Register the query submap onto the match's from ``init`` (default: the unlevelled Scan Context yaw), with
    FPFH + RANSAC as the fallback start if ``use_global`` (default ``cfg.use_global``); gate the result."""
    init = yaw_start(loop) if init is None else init
    use_global = cfg.use_global if use_global is None else use_global
    res = register(prepared[loop.s], prepared[loop.t], reg_cfg, inits=[init], use_global=use_global,
                   good=lambda r: r.fitness >= cfg.min_fitness and r.rmse_m <= cfg.max_rmse_m)
    loop.T_t_s, loop.fitness, loop.rmse_m, loop.information = res.T_target_source, res.fitness, res.rmse_m, \
        res.information
    if res.fitness < cfg.min_fitness:
        loop.reason = f"fitness {res.fitness:.2f} < {cfg.min_fitness}"
    elif res.rmse_m > cfg.max_rmse_m:
        loop.reason = f"ICP rmse {res.rmse_m:.3f} m > {cfg.max_rmse_m} m"
    else:
        loop.accepted, loop.reason = True, "verified"
    return loop


def proximity_candidates(k: int, m: int, T_local: np.ndarray, session: np.ndarray, t_ns: np.ndarray,
                         cfg: LoopConfig, H: np.ndarray | None = None) -> list[Loop]:
    """Per query keyframe of session ``k``, the keyframe of session ``m`` nearest to its predicted position
    ``H · p_s`` (``H = T_Mm_Mk``; identity within a session, where only earlier keyframes outside
    ``± exclusion_s`` count) if within ``proximity_m`` (``intra_proximity_m`` within a session); ordered along
    session ``k``."""
    H = np.eye(4) if H is None else H
    qs, ts = np.flatnonzero(session == k)[:: cfg.query_stride], np.flatnonzero(session == m)
    p_t = T_local[ts, :3, 3]
    out = []
    for q in qs:
        d = np.linalg.norm(p_t - (H[:3, :3] @ T_local[q, :3, 3] + H[:3, 3]), axis=1)
        if k == m:
            d[(ts >= q) | (np.abs(t_ns[ts] - t_ns[q]) < cfg.exclusion_s * 1e9)] = np.inf
        j = int(np.argmin(d)) if len(d) else -1
        if j >= 0 and d[j] <= (cfg.intra_proximity_m if k == m else cfg.proximity_m):
            out.append(Loop(int(q), int(ts[j]), float("nan")))
    return out


def verify_spread(candidates: list[Loop], prepare_node: Callable[[int], Prepared], T_local: np.ndarray,
                  path_m: np.ndarray, session: np.ndarray, t_ns: np.ndarray, reg_cfg: RegistrationConfig,
                  cfg: LoopConfig, on_step: Callable[[], None] | None = None) -> list[Loop]:
    """Verify loops per session pair, spread along the query session; returns the verified ones.

    Between sessions ``k`` and ``m``: Scan Context candidates (best distance first) from their yaw (+
    FPFH/RANSAC fallback) until ``min_cross_loops`` accepted loops agree on a frame hypothesis ``H``;
    then the :func:`proximity_candidates` under ``H``, from the prediction ``T_t⁻¹ H T_s`` (ICP only).
    Within a session: the proximity candidates by its own odometry. A pair stops at
    ``max_loops_per_pair`` accepted loops; a candidate whose query lies within the spacing (path length,
    see :class:`LoopConfig`) of an accepted query — or, in the prediction phase, of any tried one — is skipped.
    ``prepare_node(n)``: node ``n``'s registration cloud.
    """
    prepared: dict[int, Prepared] = {}
    by_pair: dict[tuple[int, int], list[Loop]] = {}
    for lp in sorted(candidates, key=lambda lp: lp.sc_distance):
        k, m = int(session[lp.s]), int(session[lp.t])
        if k != m:
            by_pair.setdefault((k, m), []).append(lp)
    if cfg.intra_session:
        for k in np.unique(session):
            by_pair[(int(k), int(k))] = []
    out: list[Loop] = []
    for (k, m), sc in sorted(by_pair.items()):
        accepted: list[Loop] = []
        tried: list[Loop] = []  # queries of the prediction phase, accepted or not
        H = np.eye(4) if k == m else None
        queue = list(sc) if k != m else proximity_candidates(k, m, T_local, session, t_ns, cfg)
        cap = cfg.max_loops_per_pair
        walk = float(np.ptp(path_m[session == k]))
        spacing = max(cfg.min_loop_spacing_m, walk / cap if cap else 0.0)
        while queue and (cap is None or len(accepted) < cap):
            lp = queue.pop(0)
            if on_step is not None:
                on_step()
            if any(abs(path_m[lp.s] - path_m[a.s]) < spacing for a in accepted + tried):
                continue
            for n in (lp.s, lp.t):
                if n not in prepared:
                    prepared[n] = prepare_node(n)
            if H is not None:
                verify(lp, prepared, reg_cfg, cfg, predicted(lp, T_local, H), use_global=False)
                tried.append(lp)
            else:
                verify(lp, prepared, reg_cfg, cfg, yaw_start(lp, T_local))
            out.append(lp)
            if not lp.accepted:
                continue
            accepted.append(lp)
            if H is None and len(accepted) >= cfg.min_cross_loops:
                keep = consistent_set(accepted, T_local, cfg)
                if len(keep) >= cfg.min_cross_loops:
                    H = medoid([frame_hypothesis(accepted[j], T_local) for j in keep])
                    queue = proximity_candidates(k, m, T_local, session, t_ns, cfg, H)
    return sorted(out, key=lambda lp: (lp.s, lp.t))


def _tolerance(cfg: LoopConfig, dist_m: float) -> tuple[float, float]:
    """(m, rad) tolerance between two estimates ``dist_m`` apart along the odometry."""
    return cfg.consistency_m + cfg.drift_per_m * dist_m, np.radians(cfg.consistency_deg + cfg.drift_deg_per_m * dist_m)


def check_intra(loops: list[Loop], T_local: np.ndarray, path_m: np.ndarray, cfg: LoopConfig) -> None:
    """Reject same-session loops that disagree with the session's own odometry ``T_t⁻¹ T_s``.

    ``T_local`` are the nodes' poses in their own session frames, ``path_m`` the cumulative path length.
    """
    for lp in loops:
        if not lp.accepted:
            continue
        E = se3_inverse(lp.T_t_s) @ se3_inverse(T_local[lp.t]) @ T_local[lp.s]
        tol_t, tol_r = _tolerance(cfg, abs(path_m[lp.s] - path_m[lp.t]))
        if np.linalg.norm(E[:3, 3]) > tol_t or so3_angle(E[:3, :3]) > tol_r:
            lp.accepted = False
            lp.reason = (f"disagrees with odometry by {np.linalg.norm(E[:3, 3]):.2f} m / "
                         f"{np.degrees(so3_angle(E[:3, :3])):.1f}° (tolerance {tol_t:.2f} m)")


def frame_hypothesis(lp: Loop, T_local: np.ndarray) -> np.ndarray:
    """``H = T_Mm_t · T_t_s · T_Mk_s⁻¹``: session ``k``'s map frame in session ``m``'s, from one loop."""
    return T_local[lp.t] @ lp.T_t_s @ se3_inverse(T_local[lp.s])


def consistent_set(loops: list[Loop], T_local: np.ndarray, cfg: LoopConfig) -> list[int]:
    """Indices (into ``loops``) of the largest mutually consistent subset of cross-session loops
    between one pair of sessions (maximum clique of the pairwise-consistency graph)."""
    H = [frame_hypothesis(lp, T_local) for lp in loops]
    g = nx.Graph()
    g.add_nodes_from(range(len(loops)))
    for a in range(len(loops)):
        for b in range(a + 1, len(loops)):
            D = se3_inverse(H[a]) @ H[b]
            dist = np.linalg.norm(T_local[loops[a].s, :3, 3] - T_local[loops[b].s, :3, 3]) + \
                np.linalg.norm(T_local[loops[a].t, :3, 3] - T_local[loops[b].t, :3, 3])
            tol_t, tol_r = _tolerance(cfg, dist)
            if np.linalg.norm(D[:3, 3]) <= tol_t and so3_angle(D[:3, :3]) <= tol_r:
                g.add_edge(a, b)
    if g.number_of_edges() == 0:
        return [int(np.argmax([lp.fitness for lp in loops]))] if loops else []
    clique, _ = nx.max_weight_clique(g, weight=None)
    return sorted(clique)


def medoid(Ts: list[np.ndarray]) -> np.ndarray:
    """The transform with the least summed translation + rotation distance to the others."""
    if len(Ts) == 1:
        return Ts[0]
    cost = [sum(np.linalg.norm((se3_inverse(A) @ B)[:3, 3]) + so3_angle(A[:3, :3].T @ B[:3, :3]) for B in Ts)
            for A in Ts]
    return Ts[int(np.argmin(cost))]
