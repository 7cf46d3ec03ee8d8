"""Multi-session merging against synthetic truth (tiny world) and a real sequence split in two."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sapling_jax.geometry import interpolate_poses, se3_exp, se3_inverse, so3_angle
from sapling_jax.io import InputError, Trajectory, read_cloud, read_session, read_trajectory, write_trajectory
from sapling_jax.slam.keyframes import SessionScans, from_session
from sapling_jax.slam.merge import MergeConfig, merge_sessions

try:
    from tests.conftest import real_path
except ImportError:
    from conftest import real_path


def fast_cfg(**loops) -> MergeConfig:
    cfg = MergeConfig(progress=False)
    cfg.scan_context.max_range_m = 40.0
    cfg.scan_context.threshold = 0.35
    cfg.registration.voxel_m, cfg.registration.max_corr_m, cfg.registration.fine_corr_m = 0.3, 1.0, 0.3
    cfg.loops.use_global, cfg.loops.intra_session, cfg.loops.max_loops_per_pair = False, False, 8
    cfg.loops.max_rmse_m = 0.2
    for k, v in loops.items():
        setattr(cfg.loops, k, v)
    return cfg


def test_tiny_world_sessions_merge_into_M1_within_5_cm(tiny_world):
    world = json.loads((tiny_world / "ground_truth" / "world.json").read_text())
    names = list(world["sessions"])
    scans = [from_session(read_session(tiny_world / "sessions" / n), read_cloud) for n in names]
    cfg = fast_cfg(intra_session=True, max_loops_per_pair=4)
    res = merge_sessions(scans, cfg)
    T_M1_W = np.asarray(world["sessions"][names[0]]["T_M_W"])
    truth = []
    for n in names:
        gt = read_trajectory(tiny_world / "ground_truth" / "trajectories" / f"{n}.tum")
        T_W, ok = interpolate_poses(gt.t_ns, gt.T, res.trajectories[n].t_ns)
        assert ok.all()
        truth.append(T_M1_W @ T_W)
        # the session's map frame in M1 against the truth T_M1_W · T_Mk_W⁻¹ (identity for session 1)
        T_true = T_M1_W @ se3_inverse(np.asarray(world["sessions"][n]["T_M_W"]))
        E = se3_inverse(T_true) @ res.T_M1_Mk[n]
        assert np.linalg.norm(E[:3, 3]) < 0.1 and np.degrees(so3_angle(E[:3, :3])) < 0.75
    truth = np.concatenate(truth)
    est = res.merged_trajectory()
    e = np.linalg.norm(est.positions - truth[:, :3, 3], axis=1)
    ate = float(np.sqrt(np.mean(e**2)))
    print(f"tiny: merged ATE {ate * 100:.1f} cm (no alignment, in M1), loops {len(res.loops_accepted)} accepted / "
          f"{len(res.loops_rejected)} rejected")
    assert ate < 0.05
    assert est.ids[0] == 1000 and est.ids[-1] == 2000 + len(scans[1]) - 1
    # every accepted loop agrees with the truth: no false loop got in
    for lp in res.loops_accepted:
        E = se3_inverse(lp.T_t_s) @ se3_inverse(truth[lp.t]) @ truth[lp.s]
        assert np.linalg.norm(E[:3, 3]) < 0.1, lp
    cross = [lp for lp in res.loops_accepted if res.node_session[lp.s] != res.node_session[lp.t]]
    assert len(cross) >= 2
    # verification is capped and spread: per pair ≤ max_loops_per_pair accepted, queries ≥ min_loop_spacing_m apart
    path = {n: np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(s.trajectory.positions, axis=0), axis=1))]
            for n, s in zip(names, scans, strict=True)}
    pairs: dict = {}
    for lp in res.loops_accepted:
        pairs.setdefault((res.node_session[lp.s], res.node_session[lp.t]), []).append(
            path[names[res.node_session[lp.s]]][res.node_index[lp.s]])
    assert (1, 0) in pairs and any(k == m for k, m in pairs)  # loops across and within sessions
    for d in pairs.values():
        assert len(d) <= cfg.loops.max_loops_per_pair
        assert np.all(np.diff(np.sort(d)) >= cfg.loops.min_loop_spacing_m)
    assert len(res.loops) < res.n_candidates


def _hku(first: int, last: int, stride: int):
    d = real_path("lidar_seq_hku_mb")

    def load(name):
        rows = np.loadtxt(d / name).reshape(-1, 3, 4)
        T = np.tile(np.eye(4), (len(rows), 1, 1))
        T[:, :3] = rows
        return T

    t_ns = np.round(np.loadtxt(d / "times.txt") * 1e9).astype(np.int64)
    paths = sorted((d / "Scans").glob("*.pcd"))
    idx = np.arange(first, last, stride)
    return load("odom_poses.txt"), load("optimized_poses.txt"), t_ns, paths, idx


@pytest.mark.real
def test_hku_sequence_split_in_two_sessions_merges_back():
    """Odometry of frames 160–300 split in two at frame 228; session 2 re-framed by a random SE(3); the merge
    must find the loops across the split and agree with the sequence's loop-closed (ScanContext + GTSAM) poses."""
    odo, opt, t_ns, paths, idx = _hku(160, 300, 2)
    a, b = idx[idx < 228], idx[idx >= 228]
    T_rand = se3_exp(np.array([31.0, -17.0, 4.0, 0.3, -0.2, 2.1]))
    s1 = SessionScans("s1", Trajectory(t_ns[a], se3_inverse(odo[a[0]]) @ odo[a]), lambda i: read_cloud(paths[a[i]]).xyz)
    s2 = SessionScans("s2", Trajectory(t_ns[b], T_rand @ se3_inverse(odo[b[0]]) @ odo[b]),
                      lambda i: read_cloud(paths[b[i]]).xyz)
    cfg = fast_cfg(min_cross_loops=1)
    cfg.submap_neighbours = 3
    res = merge_sessions([s1, s2], cfg)
    ref = se3_inverse(opt[a[0]]) @ opt[np.r_[a, b]]
    est = res.merged_trajectory()
    e = np.linalg.norm(est.positions - ref[:, :3, 3], axis=1)
    ate = float(np.sqrt(np.mean(e**2)))
    # the frame of session 2 in M1: T_M1_M2 = T_M1_b0 · T_rand⁻¹ with T_M1_b0 the loop-closed pose
    E = se3_inverse(ref[len(a)] @ se3_inverse(T_rand)) @ res.T_M1_Mk["s2"]
    print(f"hku split: ATE vs loop-closed poses {ate * 100:.1f} cm over {len(e)} keyframes, T_M1_M2 error "
          f"{np.linalg.norm(E[:3, 3]) * 100:.1f} cm / {np.degrees(so3_angle(E[:3, :3])):.2f}°, "
          f"loops accepted {len(res.loops_accepted)}, rejected {len(res.loops_rejected)}")
    assert len(res.loops_accepted) >= 1 and ate < 0.10
    assert np.linalg.norm(E[:3, 3]) < 0.2 and np.degrees(so3_angle(E[:3, :3])) < 1.0
    for lp in res.loops_accepted:
        Ev = se3_inverse(lp.T_t_s) @ se3_inverse(ref[lp.t]) @ ref[lp.s]
        assert np.linalg.norm(Ev[:3, 3]) < 0.15


def _toy_session(name, n=5, t0=0):
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n) * 0.5
    return SessionScans(name, Trajectory(t0 + np.arange(n, dtype=np.int64) * 10**9, T),
                        lambda i: np.random.default_rng([i, t0]).normal(size=(500, 3)), source=f"/data/{name}")


def test_bad_inputs_one_clear_error_each(tmp_path):
    traj = Trajectory(np.arange(4, dtype=np.int64) * 10**9, np.tile(np.eye(4), (4, 1, 1)))
    empty = tmp_path / "empty_session"
    write_trajectory(empty / "slam_poses.csv", traj, "vilens")
    with pytest.raises(InputError, match="has no scans"):
        from_session(read_session(empty), read_cloud)
    with pytest.raises(InputError, match="no sessions"):
        merge_sessions([], fast_cfg())
    bad = _toy_session("nan")
    bad.trajectory.T[2, 1, 3] = np.nan
    with pytest.raises(InputError, match="pose 2 .* not finite"):
        merge_sessions([bad], fast_cfg())
    dup = _toy_session("dup")
    dup.trajectory.t_ns[3] = dup.trajectory.t_ns[2]
    with pytest.raises(InputError, match="duplicate timestamps at rows 2 and 3"):
        merge_sessions([dup], fast_cfg())
    unsorted = _toy_session("unsorted")
    unsorted.trajectory.t_ns[[1, 2]] = unsorted.trajectory.t_ns[[2, 1]]
    with pytest.raises(InputError, match="unsorted timestamps at rows 1 and 2"):
        merge_sessions([unsorted], fast_cfg())
    # noise clouds share no place: session b cannot be placed in M1
    with pytest.raises(InputError, match=r"/data/b: session b: no consistent verified loop closure"):
        merge_sessions([_toy_session("a"), _toy_session("b", t0=10**12)], fast_cfg())


def test_merge_cli_session_without_scans_exit_2_nothing_written(tmp_path):
    import subprocess
    import sys

    traj = Trajectory(np.arange(4, dtype=np.int64) * 10**9, np.tile(np.eye(4), (4, 1, 1)))
    for name in ("a", "b"):
        write_trajectory(tmp_path / name / "slam_poses.csv", traj, "vilens")
    out = tmp_path / "out"
    sessions = f"sessions=[{tmp_path / 'a'},{tmp_path / 'b'}]"
    p = subprocess.run([sys.executable, "-m", "sapling_jax.cli", "merge", sessions, f"out={out}"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "individual_clouds" in lines[0] and "no scans" in lines[0], p.stderr
    assert not [f for f in out.rglob("*") if f.is_file() and ".hydra" not in f.parts and f.suffix != ".log"]
