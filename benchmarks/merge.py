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
error of each ``T_M1_Mk``, the false-loop count and the wall / CPU seconds (the 5 cm RMSE limit beside).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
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


def world_merge(world: Path, overrides: list[str]) -> None:
    """Merge a synthetic world's sessions and compare with its ground truth in ``M1``."""
    meta = json.loads((world / "ground_truth" / "world.json").read_text())
    names = list(meta["sessions"])
    dotlist = OmegaConf.from_dotlist([o.removeprefix("slam.") for o in overrides])
    cfg = MergeConfig.from_mapping(OmegaConf.merge(OmegaConf.load(CONFIG), dotlist))
    w0, c0 = time.perf_counter(), time.process_time()
    scans = [from_session(read_session(world / "sessions" / n), read_cloud) for n in names]
    res = merge_sessions(scans, cfg)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    T_M1_W = np.asarray(meta["sessions"][names[0]]["T_M_W"])
    gts = {n: read_trajectory(world / "ground_truth" / "trajectories" / f"{n}.tum") for n in names}

    def truth(n: str, t_ns: np.ndarray) -> np.ndarray:
        T_W, ok = interpolate_poses(gts[n].t_ns, gts[n].T, t_ns)
        assert ok.all(), f"{n}: poses outside the ground truth"
        return T_M1_W @ T_W

    e_kf, e_full = [], []
    for n in names:
        kf, full = res.trajectories[n], res.full_trajectories[n]
        e_kf.append(np.linalg.norm(kf.positions - truth(n, kf.t_ns)[:, :3, 3], axis=1))
        e_full.append(np.linalg.norm(full.positions - truth(n, full.t_ns)[:, :3, 3], axis=1))
        E = se3_inverse(T_M1_W @ se3_inverse(np.asarray(meta["sessions"][n]["T_M_W"]))) @ res.T_M1_Mk[n]
        print(f"{n}: keyframes {_ate(e_kf[-1])}; full stream {_ate(e_full[-1])}; T_M1_Mk error "
              f"{np.linalg.norm(E[:3, 3]) * 100:.1f} cm / {np.degrees(so3_angle(E[:3, :3])):.3f}°")
    T_true = np.concatenate([truth(n, res.trajectories[n].t_ns) for n in names])
    false = sum(np.linalg.norm((se3_inverse(lp.T_t_s) @ se3_inverse(T_true[lp.t]) @ T_true[lp.s])[:3, 3]) > 0.1
                for lp in res.loops_accepted)
    print(f"merged ATE vs truth (in M1, no alignment; limit RMSE < 5 cm): keyframes {_ate(np.concatenate(e_kf))}; "
          f"full streams {_ate(np.concatenate(e_full))}")
    print(f"loops: {res.n_candidates} candidates, {len(res.loops)} verified, {len(res.loops_accepted)} accepted, "
          f"{false} false (> 10 cm from the truth)")
    print(f"merge {wall:.1f} s wall, {cpu:.1f} s CPU; steps (wall s):",
          {k: round(v, 1) for k, v in res.timing_s.items()})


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
    args, overrides = ap.parse_known_args()
    if args.world is not None:
        world_merge(args.world, overrides)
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
    main()
