"""Merge runtime for a hectare plot with thousands of keyframes (procedural forest, known truth).

    python benchmarks/merge.py [--size-m 100] [--sessions 3] [--spacing-m 1.5] [--max-candidates 50]
    python benchmarks/merge.py --world DIR [slam.key=value ...]   # a `sapling-jax synth` world (tiny, demo, plot)

A 100 × 100 m plot of trunks and bumpy ground; each session walks the rows (lawnmower, 10 m apart,
row offsets and direction varying per session) with 1.5 m keyframe spacing, drifting odometry
(default ±0.5 % scale, ±0.005°/m yaw, signs drawn per session) and its own random map frame;
scans are the points within 20 m of the sensor, in the base frame, with 1 cm noise. Prints the
time per step (descriptors, loop verification, pose graph), keyframes per second, the ATE of the
merged trajectories against the truth (no alignment, in M1) and the accepted-false-loop count.

With ``--world`` it merges a synthetic world's sessions with the merge stage's config
(``configs/slam/default.yaml`` plus dotlist overrides) and prints the ATE (RMSE, max) of the merged
keyframes and of the full-rate trajectories against ``T_M1_W · T_W_base`` of ``ground_truth/``, the
error of each ``T_M1_Mk``, the false-loop count and the wall / CPU seconds (the 5 cm RMSE limit beside),
the keyframes' ATE after evo's SE(3) alignment (labelled; the limit is on the unaligned one), the odometry
edge counts (scan-to-scan ICP vs SLAM fallback) and the "SLAM floor" of every dome: the camera-centre error of
the merged poses over the dome's window in ``ground_truth/domes.json`` (``--json PATH`` writes all figures).

    python benchmarks/merge.py --world /tmp/plotw slam.metric_odometry.enabled=false slam.loops.intra_proximity_m=8
    # the merge before metric odometry / row-to-row loops
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from evo.core.geometry import umeyama_alignment
from omegaconf import OmegaConf
from scipy.spatial import cKDTree

from sapling_jax.geometry import interpolate_poses, make_T, se3_exp, se3_inverse, so3_angle, so3_exp
from sapling_jax.io import Trajectory, read_cloud, read_session, read_trajectory
from sapling_jax.slam.keyframes import SessionScans, from_session
from sapling_jax.slam.merge import MergeConfig, merge_sessions

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "slam" / "default.yaml"


def forest(size: float, rng: np.random.Generator) -> np.ndarray:
    n_trunks = int(0.04 * size * size)
    c = rng.uniform(0, size, (n_trunks, 2))
    r = rng.uniform(0.08, 0.4, n_trunks)
    pts = []
    for (x, y), rr in zip(c, r, strict=True):
        a = rng.uniform(0, 2 * np.pi, 150)
        pts.append(np.c_[x + rr * np.cos(a), y + rr * np.sin(a), rng.uniform(0, 8, 150)])
    g = np.mgrid[0:size:0.3, 0:size:0.3].reshape(2, -1).T
    z = 0.4 * np.sin(g[:, 0] / 7) * np.cos(g[:, 1] / 9)
    pts.append(np.c_[g, z])
    shrubs = rng.uniform(0, size, (int(0.02 * size * size), 2))
    for x, y in shrubs:
        pts.append(np.c_[rng.normal([x, y], 0.4, (60, 2)), rng.uniform(0, 1.2, 60)])
    return np.concatenate(pts)


def session_walk(size: float, k: int, spacing: float, rng: np.random.Generator) -> np.ndarray:
    rows = np.arange(5.0, size - 4, 10.0) + rng.uniform(-1, 1)
    if k % 2:
        rows = rows[::-1]
    path = []
    for j, y in enumerate(rows):
        xs = np.arange(3.0, size - 3, spacing)
        path.append(np.c_[xs if j % 2 == 0 else xs[::-1], np.full(len(xs), y)])
    return np.concatenate(path)


def _ate(e: np.ndarray) -> str:
    return f"RMSE {np.sqrt(np.mean(e**2)) * 100:.1f} cm, max {e.max() * 100:.1f} cm"


def _figures(e: np.ndarray) -> dict:
    return {"rmse_m": float(np.sqrt(np.mean(e**2))), "max_m": float(e.max()), "n": int(len(e))}


def se3_aligned_errors(est: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Position errors after evo's SE(3) Umeyama alignment of ``est`` (N, 3) onto ``ref`` (``evo_ape -a``)."""
    R, t, _ = umeyama_alignment(est.T, ref.T, with_scale=False)
    return np.linalg.norm(est @ R.T + t - ref, axis=1)


def dome_errors(world: Path, res, truth, sessions: dict) -> list[dict]:
    """Camera-centre error of the merged (full-rate) SLAM poses over each dome window of ``domes.json``:
    ``c = T_M1_base(t) · T_base_cam · 0`` at every image stamp of the window, against the truth (no alignment),
    and after an SE(3) fit over the window (the trajectory's shape error there)."""
    out = []
    for d in json.loads((world / "ground_truth" / "domes.json").read_text()):
        n, s = d["session"], sessions[d["session"]]
        full = res.full_trajectories[n]
        est_c, ref_c = [], []
        for cam, (t_img, _) in s.images.items():
            t = t_img[(t_img >= d["t_start_ns"]) & (t_img <= d["t_end_ns"])]
            T_est, ok = interpolate_poses(full.t_ns, full.T, t)
            t = t[ok]
            T_bc = s.calibration.T_base_cam[cam]
            est_c.append((T_est[ok] @ T_bc)[:, :3, 3])
            ref_c.append((truth(n, t) @ T_bc)[:, :3, 3])
        est_c, ref_c = np.concatenate(est_c), np.concatenate(ref_c)
        e = np.linalg.norm(est_c - ref_c, axis=1)
        out.append({"sapling_id": d["sapling_id"], "session": n, **_figures(e),
                    "mean_offset_m": float(np.linalg.norm((est_c - ref_c).mean(0))),
                    "se3_aligned_rmse_m": _figures(se3_aligned_errors(est_c, ref_c))["rmse_m"]})
    return out


def world_merge(world: Path, overrides: list[str], json_out: Path | None = None) -> dict:
    """Merge a synthetic world's sessions and compare with its ground truth in ``M1``."""
    meta = json.loads((world / "ground_truth" / "world.json").read_text())
    names = list(meta["sessions"])
    dotlist = OmegaConf.from_dotlist([o.removeprefix("slam.") for o in overrides])
    cfg = MergeConfig.from_mapping(OmegaConf.merge(OmegaConf.load(CONFIG), dotlist))
    w0, c0 = time.perf_counter(), time.process_time()
    sessions = {n: read_session(world / "sessions" / n) for n in names}
    scans = [from_session(sessions[n], read_cloud) for n in names]
    res = merge_sessions(scans, cfg)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    T_M1_W = np.asarray(meta["sessions"][names[0]]["T_M_W"])
    gts = {n: read_trajectory(world / "ground_truth" / "trajectories" / f"{n}.tum") for n in names}

    def truth(n: str, t_ns: np.ndarray) -> np.ndarray:
        T_W, ok = interpolate_poses(gts[n].t_ns, gts[n].T, t_ns)
        assert ok.all(), f"{n}: poses outside the ground truth"
        return T_M1_W @ T_W

    report: dict = {"world": str(world), "overrides": overrides, "sessions": {}}
    e_kf, e_full, p_kf, r_kf = [], [], [], []
    for n in names:
        kf, full = res.trajectories[n], res.full_trajectories[n]
        p_kf.append(kf.positions)
        r_kf.append(truth(n, kf.t_ns)[:, :3, 3])
        e_kf.append(np.linalg.norm(p_kf[-1] - r_kf[-1], axis=1))
        e_full.append(np.linalg.norm(full.positions - truth(n, full.t_ns)[:, :3, 3], axis=1))
        E = se3_inverse(T_M1_W @ se3_inverse(np.asarray(meta["sessions"][n]["T_M_W"]))) @ res.T_M1_Mk[n]
        print(f"{n}: keyframes {_ate(e_kf[-1])}; full stream {_ate(e_full[-1])}; T_M1_Mk error "
              f"{np.linalg.norm(E[:3, 3]) * 100:.1f} cm / {np.degrees(so3_angle(E[:3, :3])):.3f}°")
        report["sessions"][n] = {"keyframes": _figures(e_kf[-1]), "full": _figures(e_full[-1]),
                                 "T_M1_Mk_error_m": float(np.linalg.norm(E[:3, 3])),
                                 "T_M1_Mk_error_deg": float(np.degrees(so3_angle(E[:3, :3])))}
    T_true = np.concatenate([truth(n, res.trajectories[n].t_ns) for n in names])
    false = sum(np.linalg.norm((se3_inverse(lp.T_t_s) @ se3_inverse(T_true[lp.t]) @ T_true[lp.s])[:3, 3]) > 0.1
                for lp in res.loops_accepted)
    intra = sum(res.node_session[lp.s] == res.node_session[lp.t] for lp in res.loops_accepted)
    e_al = se3_aligned_errors(np.concatenate(p_kf), np.concatenate(r_kf))
    print(f"merged ATE vs truth (in M1, no alignment; limit RMSE < 5 cm): keyframes {_ate(np.concatenate(e_kf))}; "
          f"full streams {_ate(np.concatenate(e_full))}")
    print(f"merged keyframes ATE after evo-style SE(3) Umeyama alignment to the truth (evo_ape -a; not the "
          f"figure the limit applies to): {_ate(e_al)}")
    print(f"loops: {res.n_candidates} candidates, {len(res.loops)} verified, {len(res.loops_accepted)} accepted "
          f"({intra} within a session), {false} false (> 10 cm from the truth)")
    odo = res.residuals.get("odometry_edges", {})
    print(f"odometry edges: {odo.get('icp', 0)} scan-to-scan ICP, {odo.get('slam', 0)} SLAM "
          f"(fallback reasons {odo.get('fallback_reasons', {})})")
    for n, c in odo.get("calibration", {}).items():
        drift = meta["sessions"][n].get("drift", {})
        print(f"  {n} fitted SLAM bias: scale {c['scale_error'] * 100:+.3f} ± {c['scale_error_se'] * 100:.3f} % "
              f"(simulated {drift.get('scale_error', float('nan')) * 100:+.3f} %), rotation rates "
              f"{np.round(c['rot_rate_deg_per_m'], 4).tolist()} °/m (simulated yaw "
              f"{drift.get('yaw_bias_deg_per_m', float('nan')):+.4f}), applied {c['applied']}, {c['n_steps']} steps")
    print(f"merge {wall:.1f} s wall, {cpu:.1f} s CPU; steps (wall s):",
          {k: round(v, 1) for k, v in res.timing_s.items()})
    domes = dome_errors(world, res, truth, sessions)
    print("SLAM floor around each dome (camera-centre error of the merged poses vs truth over the dome window):")
    for d in domes:
        print(f"  {d['session']} {d['sapling_id']}: RMSE {d['rmse_m'] * 100:.1f} cm, max {d['max_m'] * 100:.1f} cm, "
              f"mean offset {d['mean_offset_m'] * 100:.1f} cm, after SE(3) fit over the window "
              f"{d['se3_aligned_rmse_m'] * 100:.2f} cm ({d['n']} images)")
    dr = np.array([d["rmse_m"] for d in domes])
    print(f"  over {len(domes)} domes: median RMSE {np.median(dr) * 100:.1f} cm, worst {dr.max() * 100:.1f} cm")
    report.update({"keyframes": _figures(np.concatenate(e_kf)), "full": _figures(np.concatenate(e_full)),
                   "keyframes_se3_aligned": _figures(e_al), "loops_candidates": res.n_candidates,
                   "loops_verified": len(res.loops), "loops_accepted": len(res.loops_accepted),
                   "loops_accepted_intra": int(intra), "loops_false": int(false), "odometry_edges": odo,
                   "wall_s": wall, "cpu_s": cpu, "timing_s": res.timing_s, "domes": domes})
    if json_out is not None:
        json_out.write_text(json.dumps(report, indent=1))
    return report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size-m", type=float, default=100.0)
    ap.add_argument("--sessions", type=int, default=3)
    ap.add_argument("--spacing-m", type=float, default=1.5)
    ap.add_argument("--max-candidates", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scale-error", type=float, default=0.005)
    ap.add_argument("--yaw-deg-per-m", type=float, default=0.005)
    ap.add_argument("--world", type=Path, default=None, help="a synthetic world to merge against its truth")
    ap.add_argument("--json", type=Path, default=None, help="with --world: also write the figures to this JSON")
    args, overrides = ap.parse_known_args()
    if args.world is not None:
        world_merge(args.world, overrides, args.json)
        return
    rng = np.random.default_rng(args.seed)
    world = forest(args.size_m, rng)
    tree = cKDTree(world[:, :2])
    sessions, truth, raw = [], [], []
    for k in range(args.sessions):
        xy = session_walk(args.size_m, k, args.spacing_m, rng)
        d = np.gradient(xy, axis=0)
        yaw = np.arctan2(d[:, 1], d[:, 0])
        T_W = np.stack([make_T(so3_exp(np.array([0.0, 0.0, a])), np.r_[p, 1.5]) for a, p in zip(yaw, xy, strict=True)])
        # drifting odometry: scale error and a yaw bias per metre, integrated step by step
        # each session drifts its own way (random signs): a drift common to all sessions is unobservable by loops
        scale, yaw_rate = 1.0 + rng.choice([-1, 1]) * args.scale_error, rng.choice([-1, 1]) * args.yaw_deg_per_m
        T_odo = [T_W[0]]
        for i in range(1, len(T_W)):
            step = se3_inverse(T_W[i - 1]) @ T_W[i]
            step[:3, 3] *= scale
            dyaw = np.radians(yaw_rate) * np.linalg.norm(step[:3, 3])
            step = step @ make_T(so3_exp(np.array([0.0, 0.0, dyaw])), np.zeros(3))
            T_odo.append(T_odo[-1] @ step)
        T_M_W = se3_exp(np.r_[rng.uniform(-50, 50, 3), 0.0, 0.0, rng.uniform(-np.pi, np.pi)]) if k else np.eye(4)
        T_M = T_M_W @ np.stack(T_odo)
        t_ns = np.int64(k) * 10**13 + np.arange(len(xy), dtype=np.int64) * 10**9

        def load(i, T_W=T_W, seed=k):
            idx = tree.query_ball_point(T_W[i, :2, 3], 20.0)
            p = world[idx]
            p = p[np.random.default_rng([seed, i]).random(len(p)) < 0.5]
            T = se3_inverse(T_W[i])
            return p @ T[:3, :3].T + T[:3, 3] + np.random.default_rng([seed, i, 1]).normal(0, 0.01, p.shape)

        sessions.append(SessionScans(f"s{k + 1}", Trajectory(t_ns, T_M), load))
        truth.append(T_W)
        raw.append(se3_inverse(T_M_W) @ T_M)  # the session's own odometry placed with its true frame
    n_kf = sum(len(s) for s in sessions)
    print(f"plot {args.size_m:.0f} × {args.size_m:.0f} m, {len(world)} world points, {args.sessions} sessions, "
          f"{n_kf} keyframes ({[len(s) for s in sessions]})")
    cfg = MergeConfig(progress=True)
    cfg.scan_context.max_range_m, cfg.scan_context.threshold = 20.0, 0.3
    cfg.submap_neighbours = 1
    cfg.registration.voxel_m, cfg.registration.max_corr_m, cfg.registration.fine_corr_m = 0.3, 1.0, 0.3
    cfg.loops.max_candidates_per_pair, cfg.loops.use_global = args.max_candidates, False
    t0 = time.perf_counter()
    res = merge_sessions(sessions, cfg)
    wall = time.perf_counter() - t0
    T_true = np.concatenate(truth)
    est = res.merged_trajectory()
    e = np.linalg.norm(est.positions - T_true[:, :3, 3], axis=1)
    false = sum(np.linalg.norm((se3_inverse(lp.T_t_s) @ se3_inverse(T_true[lp.t]) @ T_true[lp.s])[:3, 3]) > 0.3
                for lp in res.loops_accepted)
    print("timing (s):", {k: round(v, 1) for k, v in res.timing_s.items()})
    print(f"total {wall:.0f} s for {n_kf} keyframes = {n_kf / wall:.1f} keyframes/s; loops: {len(res.loops)} verified "
          f"candidates, {len(res.loops_accepted)} accepted, {false} false")
    e_raw = np.linalg.norm(np.concatenate(raw)[:, :3, 3] - T_true[:, :3, 3], axis=1)
    print(f"merged ATE vs truth (M1, no alignment): rmse {np.sqrt(np.mean(e**2)):.3f} m, max {e.max():.3f} m; "
          f"odometry alone in the true frames: rmse {np.sqrt(np.mean(e_raw**2)):.3f} m")


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/merge.py")
