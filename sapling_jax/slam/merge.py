"""Merge LiDAR SLAM sessions into one pose graph in session 1's map frame ``M1``.

1. Keyframe submaps, levelled by the SLAM roll/pitch → Scan Context descriptors; candidates between
   sessions (and within one).
2. Verification (:func:`.loops.verify_spread`), point-to-plane/GICP ICP gated on fitness and RMSE:
   between two sessions from the Scan Context yaw (FPFH + RANSAC fallback) until two loops agree on
   ``T_Mm_Mk``, then from that prediction for the keyframes it brings within ``proximity_m``; within a
   session from its odometry. Per pair at most ``max_loops_per_pair``, ``min_loop_spacing_m`` apart
   along the walk. Same-session loops are checked against odometry, cross-session loops by their
   frame hypotheses ``T_Mm_Mk`` (maximum consistent set).
   Within a session the candidates include the adjacent lawnmower row (``intra_proximity_m``).
3. Initial ``T_M1_Mk`` from the consistent loops; pose graph with per-session odometry edges and robust
   loop edges, node 0 (session 1's first keyframe) anchored; open3d LM; loops the robust kernel
   prunes or that keep a large residual are rejected and the graph re-optimised. The odometry edges are
   metric (:mod:`.odometry`, ``metric_odometry``): consecutive scans registered by ICP either calibrate the
   session's SLAM scale / rotation-rate bias (``calibrate``, default) or replace its steps (``replace``) —
   loops cannot see a drift every session shares, nor a scale error along rows between adjacent rows.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields, is_dataclass, replace

import numpy as np
import open3d as o3d
from tqdm import tqdm

from sapling_jax.geometry import interpolate_poses, se3_inverse
from sapling_jax.georef.checks import check_trajectory
from sapling_jax.io.errors import InputError
from sapling_jax.io.trajectory import Trajectory, session_pose_id

from .keyframes import SessionScans, from_session
from .loops import (
    Loop,
    LoopConfig,
    check_intra,
    consistent_set,
    find_candidates,
    frame_hypothesis,
    medoid,
    verify_spread,
)
from .odometry import MetricOdometryConfig, calibrate, session_steps
from .pose_graph import Edge, edge_residual, odometry_information, optimise
from .registration import RegistrationConfig, prepare
from .scan_context import ScanContextConfig, ScanContextDatabase, levelling, scan_context


def _scan_context() -> ScanContextConfig:
    return ScanContextConfig(max_range_m=40.0, threshold=0.3)


def _registration() -> RegistrationConfig:
    # 0.35 m voxels: loop translation error vs truth on demo 1.30 cm (0.25 m: 1.38 cm) at 0.6x the ICP time; the
    # coarse levels bring the odometry / frame-hypothesis predictions within the fine radius (no full-res pass)
    return RegistrationConfig(voxel_m=0.35, max_corr_m=1.0, fine_corr_m=0.3, full_res_coarse_pass=False)


def _loops() -> LoopConfig:
    return LoopConfig(max_rmse_m=0.2)


@dataclass
class MergeConfig:
    """Merging options. These defaults are the source of truth; ``configs/slam/default.yaml`` mirrors them
    (``tests/test_slam_config.py`` checks that the two agree)."""

    submap_neighbours: int = 2
    submap_voxel_m: float = 0.1
    scan_context: ScanContextConfig = field(default_factory=_scan_context)
    registration: RegistrationConfig = field(default_factory=_registration)
    loops: LoopConfig = field(default_factory=_loops)
    metric_odometry: MetricOdometryConfig = field(default_factory=MetricOdometryConfig)
    sigma_rot_deg: float = 0.05
    sigma_trans_m: float = 0.005
    odometry_drift: float = 0.01
    graph_max_corr_m: float = 0.3
    edge_prune_threshold: float = 0.25
    max_loop_residual_m: float = 0.3
    max_loop_residual_deg: float = 2.0
    rounds: int = 3
    progress: bool = True

    def check(self) -> MergeConfig:
        """Raises InputError for option values no merge could run with (checked before any work)."""
        mo = self.metric_odometry
        if mo.enabled and mo.mode not in ("replace", "calibrate"):
            raise InputError("metric_odometry.mode", f"must be 'replace' or 'calibrate', got {mo.mode!r}")
        return self

    @classmethod
    def from_mapping(cls, cfg) -> MergeConfig:
        """The defaults with the keys of a (nested) dict / OmegaConf node replaced."""
        return _from_mapping(cls(), cfg)


def _from_mapping(base, cfg):
    kw = {}
    for f in fields(base):
        if cfg is None or f.name not in cfg:
            continue
        cur, v = getattr(base, f.name), cfg[f.name]
        kw[f.name] = _from_mapping(cur, v) if is_dataclass(cur) else (tuple(v) if isinstance(cur, tuple) else v)
    return replace(base, **kw)


@dataclass
class MergeResult:
    """Everything the merge found.

    Attributes:
        names: session names in order (session ``k = 1 … K`` is ``names[k−1]``).
        trajectories: per session, the optimised keyframe poses ``T_M1_base`` with ids ``1000·k + i``.
        T_M1_Mk: per session, its map frame in ``M1``: ``T_M1_b0 · T_Mk_b0⁻¹`` at its first keyframe (a SLAM
            map starts at its first pose; a rigid fit over the whole walk would absorb the drift — 10–26 cm
            off the truth on ``demo``). Apply it to single poses near the start only; the merged
            trajectories carry the drift-corrected poses.
        loops: every verified candidate with its verdict (``accepted``, ``reason``); node indices global.
        node_session, node_index: session (0-based) and keyframe index of each global node.
        residuals: loop/odometry residual statistics after optimisation.
        timing_s: seconds per step.
        full_trajectories: per session, every pose of its full pose stream re-expressed in ``M1``
            (keyframe corrections interpolated), with the session's own ids.
        n_candidates: place-recognition candidates found between sessions (``loops`` holds those verified).
    """

    names: list[str]
    trajectories: dict[str, Trajectory]
    T_M1_Mk: dict[str, np.ndarray]
    loops: list[Loop]
    node_session: np.ndarray
    node_index: np.ndarray
    residuals: dict
    timing_s: dict
    full_trajectories: dict[str, Trajectory] = field(default_factory=dict)
    n_candidates: int = 0

    @property
    def loops_accepted(self) -> list[Loop]:
        return [lp for lp in self.loops if lp.accepted]

    @property
    def loops_rejected(self) -> list[Loop]:
        return [lp for lp in self.loops if not lp.accepted]

    def merged_trajectory(self) -> Trajectory:
        """All sessions' keyframes in ``M1``, ids ``1000·k + i``, ordered by session then time."""
        trajs = [self.trajectories[n] for n in self.names]
        return Trajectory(np.concatenate([t.t_ns for t in trajs]), np.concatenate([t.T for t in trajs]),
                          np.concatenate([t.ids for t in trajs]), "M1")

    def summary(self) -> dict:
        """The ``merge.json`` body."""
        by_pair: dict[str, int] = {}
        for lp in self.loops_accepted:
            a, b = self.names[self.node_session[lp.t]], self.names[self.node_session[lp.s]]
            key = f"{a}<-{b}"
            by_pair[key] = by_pair.get(key, 0) + 1
        return {
            "n_sessions": len(self.names), "sessions": self.names,
            "n_keyframes": {n: len(self.trajectories[n]) for n in self.names},
            "loops_candidates": self.n_candidates, "loops_verified": len(self.loops),
            "loops_accepted": len(self.loops_accepted),
            "loops_rejected": len(self.loops_rejected), "loops_accepted_by_pair": by_pair,
            "T_M1_Mk": {n: self.T_M1_Mk[n] for n in self.names}, "residuals": self.residuals,
            "timing_s": self.timing_s,
        }


def merge_sessions(sessions: list, cfg: MergeConfig | dict | None = None) -> MergeResult:
    """Merge sessions (:class:`SessionScans` or :class:`sapling_jax.io.Session`) into ``M1``.

    Raises:
        InputError: no sessions, a session without scans or with bad poses, or a session no verified
            loop connects to the ones merged before it.
    """
    cfg = cfg if isinstance(cfg, MergeConfig) else MergeConfig.from_mapping(cfg or {})
    cfg.check()
    mo = cfg.metric_odometry
    if not sessions:
        raise InputError(None, "no sessions to merge")
    scans = [s if isinstance(s, SessionScans) else _from_io(s) for s in sessions]
    names = [s.name for s in scans]
    if len(set(names)) != len(names):
        raise InputError(None, f"session names must be unique, got {names}")
    for s in scans:
        check_trajectory(s.trajectory, s.source, f"session {s.name} keyframe poses")
        if len(s) > 1000:
            raise InputError(s.source, f"session {s.name} has {len(s)} keyframes; ids 1000·k + i allow at most 1000")
    timing: dict[str, float] = {}
    t0 = time.perf_counter()

    # 1. descriptors of every keyframe submap
    offsets, node_session, node_index = {}, [], []
    for k, s in enumerate(scans):
        offsets[k] = len(node_session)
        node_session += [k] * len(s)
        node_index += list(range(len(s)))
    node_session, node_index = np.asarray(node_session), np.asarray(node_index)
    T_local = np.concatenate([s.trajectory.T for s in scans])
    t_ns = np.concatenate([s.trajectory.t_ns for s in scans])
    path_m = np.concatenate([np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(s.trajectory.positions, axis=0), axis=1))]
                             for s in scans])
    submaps = []
    for s in scans:
        for i in tqdm(range(len(s)), desc=f"submaps {s.name}", disable=not cfg.progress, leave=False):
            submaps.append(s.submap(i, cfg.submap_neighbours, cfg.submap_voxel_m))
            if len(submaps[-1]) < 10:
                raise InputError(s.source, f"session {s.name}: keyframe {i} has only {len(submaps[-1])} points")
    desc = np.stack([scan_context(p @ levelling(T).T, cfg.scan_context) for p, T in zip(submaps, T_local, strict=True)])
    dbs = {k: ScanContextDatabase(desc[offsets[k]:offsets[k] + len(s)], cfg.scan_context) for k, s in enumerate(scans)}
    timing["descriptors"] = time.perf_counter() - t0

    # 2. candidates and verification
    t1 = time.perf_counter()
    # place recognition between sessions only: within one, odometry proposes the candidates (verify_spread)
    candidates = find_candidates(desc, node_session, t_ns, cfg.scan_context.threshold, dbs, offsets,
                                 replace(cfg.loops, intra_session=False), T_local)
    with tqdm(desc="verify loops", unit="candidate", disable=not cfg.progress, leave=False) as bar:
        loops = verify_spread(candidates, lambda n: prepare(submaps[n], cfg.registration, features=False), T_local,
                              path_m, node_session, t_ns, cfg.registration, cfg.loops, bar.update)
    timing["loops"] = time.perf_counter() - t1

    # 3. consistency, initial frames
    intra = [lp for lp in loops if node_session[lp.s] == node_session[lp.t]]
    check_intra(intra, T_local, path_m, cfg.loops)
    cross: dict[tuple[int, int], list[Loop]] = {}
    for lp in loops:
        k, m = int(node_session[lp.s]), int(node_session[lp.t])
        if lp.accepted and k != m:
            cross.setdefault((k, m), []).append(lp)
    hyp: dict[tuple[int, int], np.ndarray] = {}
    for pair, lps in cross.items():
        keep = set(consistent_set(lps, T_local, cfg.loops))
        for j, lp in enumerate(lps):
            if j not in keep:
                lp.accepted, lp.reason = False, "inconsistent with the other loops between these sessions"
        good = [lps[j] for j in sorted(keep)]
        if len(good) >= cfg.loops.min_cross_loops:
            hyp[pair] = medoid([frame_hypothesis(lp, T_local) for lp in good])
        else:
            for lp in good:
                lp.accepted, lp.reason = False, f"fewer than {cfg.loops.min_cross_loops} consistent loops"
    T_M1_Mk0 = {0: np.eye(4)}
    for k in range(1, len(scans)):
        opts = [(len(cross.get((k, m), [])), m) for m in range(k) if (k, m) in hyp and m in T_M1_Mk0]
        if not opts:
            n_cand = sum(node_session[lp.s] == k and node_session[lp.t] < k for lp in candidates)
            n_ok = sum(node_session[lp.s] == k and node_session[lp.t] < k and lp.reason != ""
                       and not lp.reason.startswith(("fitness", "ICP")) for lp in loops)
            raise InputError(scans[k].source, f"session {scans[k].name}: no consistent verified loop closure to "
                                              f"{names[:k]} ({n_cand} place-recognition candidates, {n_ok} "
                                              f"passed registration, {cfg.loops.min_cross_loops} consistent "
                                              f"needed) — it cannot be placed in M1")
        _, m = max(opts)
        T_M1_Mk0[k] = T_M1_Mk0[m] @ hyp[(k, m)]
    T0 = np.stack([T_M1_Mk0[int(k)] @ T for k, T in zip(node_session, T_local, strict=True)])

    # 4. pose graph, robust rounds
    t2 = time.perf_counter()
    odo, odo_stats = [], {"mode": cfg.metric_odometry.mode if cfg.metric_odometry.enabled else "slam", "icp": 0,
                          "slam": 0, "fallback_reasons": {}, "calibration": {}}
    with tqdm(total=len(T_local) - len(scans), desc="metric odometry", unit="step",
              disable=not (cfg.progress and mo.enabled), leave=False) as bar:
        for k, s in enumerate(scans):
            T_s = se3_inverse(s.trajectory.T[:-1]) @ s.trajectory.T[1:]  # SLAM steps T_i_{i+1}
            steps = session_steps(s.trajectory.T, s.scan, mo, bar.update) if mo.enabled else []
            for st in steps:
                if not st.ok:
                    why = st.reason.split(" ")[0]
                    odo_stats["fallback_reasons"][why] = odo_stats["fallback_reasons"].get(why, 0) + 1
            odo_stats["icp"] += sum(st.ok for st in steps)
            if steps and mo.mode == "calibrate":
                T_s, cal = calibrate(T_s, steps, mo.min_sigmas)
                odo_stats["calibration"][s.name] = cal.summary()
            for i in range(len(s) - 1):
                a, b = offsets[k] + i, offsets[k] + i + 1
                if steps and mo.mode == "replace" and steps[i].ok:  # scan b into keyframe a, ICP information
                    odo.append(Edge(b, a, steps[i].T_i_j, steps[i].information, False))
                    continue
                odo_stats["slam"] += 1
                T_ba = se3_inverse(T_s[i])
                odo.append(Edge(a, b, T_ba, odometry_information(T_ba, np.radians(cfg.sigma_rot_deg),
                                                                 cfg.sigma_trans_m, cfg.odometry_drift), False))
    timing["odometry"] = time.perf_counter() - t2
    t3 = time.perf_counter()
    T_opt = T0
    for _ in range(max(1, cfg.rounds)):
        acc = [lp for lp in loops if lp.accepted]
        edges = odo + [Edge(lp.s, lp.t, lp.T_t_s, lp.information, True) for lp in acc]
        T_opt, kept = optimise(T0, edges, cfg.graph_max_corr_m, cfg.edge_prune_threshold)
        changed = False
        for lp, ok in zip(acc, kept[len(odo):], strict=True):
            r_t, r_r = edge_residual(T_opt, Edge(lp.s, lp.t, lp.T_t_s, lp.information, True))
            if not ok:
                lp.accepted, lp.reason, changed = False, "pruned by the robust kernel (line process)", True
            elif r_t > cfg.max_loop_residual_m or np.degrees(r_r) > cfg.max_loop_residual_deg:
                lp.accepted, changed = False, True
                lp.reason = f"residual {r_t:.2f} m / {np.degrees(r_r):.2f}° after optimisation"
        if not changed:
            break
    timing["pose_graph"] = time.perf_counter() - t3

    # 5. results
    trajectories, T_M1_Mk, full = {}, {}, {}
    for k, s in enumerate(scans):
        sl = slice(offsets[k], offsets[k] + len(s))
        ids = session_pose_id(k + 1, np.arange(len(s)))
        trajectories[s.name] = Trajectory(s.trajectory.t_ns.copy(), T_opt[sl], ids, "M1", {"session": s.name})
        if s.full_trajectory is not None:
            full[s.name] = reexpress(s.full_trajectory, s.trajectory.t_ns, T_opt[sl] @ se3_inverse(T_local[sl]))
        T_M1_Mk[s.name] = T_opt[offsets[k]] @ se3_inverse(T_local[offsets[k]])
    acc = [lp for lp in loops if lp.accepted]
    loop_res = np.array([edge_residual(T_opt, Edge(lp.s, lp.t, lp.T_t_s, lp.information, True)) for lp in acc])
    odo_res = np.array([edge_residual(T_opt, e) for e in odo]) if odo else np.zeros((0, 2))
    residuals = {
        "loop_rmse_m": _rms(loop_res[:, 0]) if len(acc) else None,
        "loop_rmse_deg": _rms(np.degrees(loop_res[:, 1])) if len(acc) else None,
        "loop_max_m": float(loop_res[:, 0].max()) if len(acc) else None,
        "odometry_rmse_m": _rms(odo_res[:, 0]) if len(odo) else None,
        "odometry_rmse_deg": _rms(np.degrees(odo_res[:, 1])) if len(odo) else None,
        "mean_fitness": float(np.mean([lp.fitness for lp in acc])) if acc else None,
        "mean_icp_rmse_m": float(np.mean([lp.rmse_m for lp in acc])) if acc else None,
        "odometry_edges": odo_stats,
    }
    timing["total"] = time.perf_counter() - t0
    return MergeResult(names, trajectories, T_M1_Mk, loops, node_session, node_index, residuals, timing, full,
                       len(candidates))


def reexpress(full: Trajectory, kf_t_ns: np.ndarray, C: np.ndarray) -> Trajectory:
    """Every pose of a session in ``M1``: ``T_M1_base(t) = C(t) · T_Mk_base(t)`` with the keyframe corrections
    ``C_i = T_M1_i · T_Mk_i⁻¹`` interpolated in time (held constant before the first / after the last)."""
    t = np.clip(full.t_ns, kf_t_ns[0], kf_t_ns[-1])
    C_t = interpolate_poses(kf_t_ns, C, t)[0] if len(kf_t_ns) > 1 else np.broadcast_to(C[0], (len(t), 4, 4))
    return Trajectory(full.t_ns.copy(), C_t @ full.T, full.ids.copy(), "M1", dict(full.meta))


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _from_io(session) -> SessionScans:
    from sapling_jax.io import read_cloud

    return from_session(session, read_cloud)


def merged_map(result: MergeResult, sessions: list, voxel_m: float = 0.2) -> np.ndarray:
    """(N, 3) voxel-downsampled map in ``M1``: every keyframe scan at its optimised pose."""
    scans = [s if isinstance(s, SessionScans) else _from_io(s) for s in sessions]
    pcd = o3d.geometry.PointCloud()
    for s in scans:
        traj = result.trajectories[s.name]
        for i in range(len(s)):
            T = traj.T[i]
            part = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(s.scan(i) @ T[:3, :3].T + T[:3, 3]))
            pcd += part.voxel_down_sample(voxel_m)
        pcd = pcd.voxel_down_sample(voxel_m)
    return np.asarray(pcd.points)
