"""SfM + loose-coupling figures beside the issue's targets (2 CPU cores).

    python benchmarks/sfm.py real               # COLMAP on all 81 fruit_nerf images vs its transforms.json
    python benchmarks/sfm.py synth [--world D]  # a synthetic dome vs ground truth (renders a 192×144 world if no D)
    python benchmarks/sfm.py synth --world D --merge RUN/map/merge  # aligned to the merged trajectory in M1
    python benchmarks/sfm.py synth --world D --merge M --dome all     # every dome: one table row each

Real: registration rate, aligned camera-centre RMSE relative to the scene size, runtime (wall and process
CPU seconds: on a shared machine the wall time says little, CPU / 2 bounds the idle 2-core wall time).
Synthetic (target: ≥ 90 % registered, centre error < 2 cm, rotation < 0.5°, scale error < 1 %, with the
simulated SLAM noise and drift): the aligned poses ``Z^{M}`` against the true camera poses ``T_M_W · T_W_cam``.
Printed beside them: the SLAM camera centres' own error against the same truth (the floor any alignment
to SLAM inherits: drift accumulated before the dome), the SfM shape error (best Sim(3) of the SfM
centres onto the truth) and the errors against the truth carried into the drifted SLAM frame at the dome
(best Sim(3) truth → SLAM centres), i.e. with the SLAM's own drift removed.
With ``--merge`` the dome is aligned to the merge stage's full-rate trajectory of its session in ``M1``
(``trajectories/<session>.csv``, what the pipeline uses) and compared with the truth in ``M1``.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sapling_jax.geometry import umeyama  # noqa: E402
from sapling_jax.io import read_session, read_trajectory, read_transforms_json  # noqa: E402
from sapling_jax.sfm import SfmConfig, rotation_errors_deg, run_dome, run_reference, scene_extent  # noqa: E402


def real(args) -> dict:
    root = REPO.parent / "shared" / "data" / "real" / "fruit_nerf"
    reference = read_transforms_json(root / "transforms.json")
    images = sorted((root / "newfruit_small").glob("*.jpg"))[: args.n]
    cfg = SfmConfig.from_dict({"colmap": {"max_image_size": args.max_image_size, "max_num_features": 2048,
                                          "matchers": ["sequential", "exhaustive"]}, "inlier_threshold_m": None})
    t0, c0 = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory() as work:
        res = run_reference(images, reference, cfg, Path(work))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    by_name = {p.name: i for i, p in enumerate(reference.image_paths)}
    ref = reference.T_frame_cam[[by_name[p.name] for p in res.frames.image_paths]].copy()
    ref[:, :3, 3] += reference.offset
    ours = res.frames.T_frame_cam.copy()
    ours[:, :3, 3] += res.frames.offset
    err = np.linalg.norm(ours[:, :3, 3] - ref[:, :3, 3], axis=1)
    rot = rotation_errors_deg(ours, ref)
    return {"images": len(images), "registered": res.stats["n_registered"],
            "registration_rate": res.stats["registration_rate"],
            "centre_rmse_rel_all": float(np.sqrt(np.mean(err**2)) / scene_extent(ref[:, :3, 3])),
            "centre_rmse_rel_inliers": res.stats["align_rmse_rel"], "n_inliers": res.stats["n_inliers"],
            "rot_median_deg": float(np.median(rot)), "rot_p90_deg": float(np.percentile(rot, 90)),
            "runtime_s": res.stats["runtime_s"], "wall_s": wall, "cpu_s": cpu, "max_image_size": args.max_image_size}


def synth_world(args) -> Path:
    if args.world:
        return Path(args.world)
    from sapling_jax.synth.world import load_preset, synthesize

    cfg = copy.deepcopy(load_preset("tiny"))
    cfg["camera"].update(width=args.width, height=args.height)
    cfg["sessions"] = cfg["sessions"][:1]
    cfg["tls"]["enabled"] = False
    out = Path(tempfile.mkdtemp(prefix="sfm_bench_world_"))
    t0 = time.perf_counter()
    synthesize(cfg, out, seed=args.seed)
    print(f"synthesised {args.width}x{args.height} world in {time.perf_counter() - t0:.0f} s: {out}")
    return out


def synth(args) -> dict:
    world_dir = synth_world(args)
    gt = world_dir / "ground_truth"
    dome = json.loads((gt / "domes.json").read_text())[int(args.dome)]
    world = json.loads((gt / "world.json").read_text())
    T_M_W = np.asarray(world["sessions"][dome["session"]]["T_M_W"])
    session = read_session(world_dir / "sessions" / dome["session"])
    trajectory = session.trajectory
    if args.merge:  # the map frame is M1, session 1's
        T_M_W = np.asarray(world["sessions"][next(iter(world["sessions"]))]["T_M_W"])
        trajectory = read_trajectory(Path(args.merge) / "trajectories" / f"{dome['session']}.csv")
    sap = next(s for s in world["saplings"] if s["id"] == dome["sapling_id"])
    centre_M = (T_M_W @ np.r_[np.asarray(sap["position_W"]) + [0, 0, 0.5 * sap["height_m"]], 1.0])[:3]
    images = {c: [p for t, p in zip(*v) if dome["t_start_ns"] <= t <= dome["t_end_ns"]]
              for c, v in session.images.items()}
    t0, c0 = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory() as work:
        res = run_dome(images, session.calibration, trajectory, SfmConfig.from_dict(json.loads(args.cfg)),
                       Path(work), centre_M=centre_M)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    truth = read_transforms_json(gt / "saplings" / dome["sapling_id"] / dome["session"] / "transforms.json")
    key = {(p.parent.name, p.name): i for i, p in enumerate(truth.image_paths)}
    mine = [i for i, p in enumerate(res.frames.image_paths) if (p.parent.name, p.name) in key]
    T_true = truth.T_frame_cam[[key[(p.parent.name, p.name)] for p in np.array(res.frames.image_paths)[mine]]]
    T_true[:, :3, 3] += truth.offset
    T_true = T_M_W @ T_true
    ours = res.frames.T_frame_cam[mine].copy()
    ours[:, :3, 3] += res.frames.offset
    err = np.linalg.norm(ours[:, :3, 3] - T_true[:, :3, 3], axis=1)
    rot = rotation_errors_deg(ours, T_true)
    # the scale COLMAP's frame really has: Umeyama of the unaligned SfM centres onto the true ones
    in_model = {p: i for i, p in enumerate(res.model.image_paths)}
    T_F = res.model.T_F_cam[[in_model[res.frames.image_paths[i]] for i in mine]]
    R_t, t_t, s_true = umeyama(T_F[:, :3, 3], T_true[:, :3, 3])
    shape = np.linalg.norm(s_true * T_F[:, :3, 3] @ R_t.T + t_t - T_true[:, :3, 3], axis=1)
    slam = np.linalg.norm(res.centres_ref[mine] - T_true[:, :3, 3], axis=1)
    # the truth carried into the drifted SLAM frame around the dome (best Sim(3) truth → SLAM centres):
    # what loose coupling can at best reproduce, since it aligns to SLAM by design
    R_d, t_d, s_d = umeyama(T_true[:, :3, 3], res.centres_ref[mine])
    T_true_slam = T_true.copy()
    T_true_slam[:, :3, :3] = R_d @ T_true[:, :3, :3]
    T_true_slam[:, :3, 3] = s_d * T_true[:, :3, 3] @ R_d.T + t_d
    err_d = np.linalg.norm(ours[:, :3, 3] - T_true_slam[:, :3, 3], axis=1)
    rot_d = rotation_errors_deg(ours, T_true_slam)
    return {"truth_images": len(truth), "input_images": res.stats["n_images"],
            "kept_of_truth": len(mine), "kept_rate_truth": len(mine) / len(truth),
            "registration_rate": res.stats["registration_rate"], "n_dropped_outliers": res.stats["n_dropped_outliers"],
            "centre_rmse_m": float(np.sqrt(np.mean(err**2))), "centre_max_m": float(err.max()),
            "rot_median_deg": float(np.median(rot)), "rot_max_deg": float(rot.max()),
            "scale_error": float(res.stats["scale"] / s_true - 1), "align_rmse_m_vs_slam": res.stats["align_rmse_m"],
            "slam_centre_rmse_m": float(np.sqrt(np.mean(slam**2))), "slam_centre_max_m": float(slam.max()),
            "sfm_shape_rmse_m": float(np.sqrt(np.mean(shape**2))),
            "drift_removed_centre_rmse_m": float(np.sqrt(np.mean(err_d**2))),
            "drift_removed_centre_max_m": float(err_d.max()),
            "drift_removed_rot_median_deg": float(np.median(rot_d)), "drift_removed_rot_max_deg": float(rot_d.max()),
            "slam_dome_scale_error": float(s_d - 1),
            "slam_drift_max_m": world["sessions"][dome["session"]]["drift"]["max_error_m"],
            "runtime_s": res.stats["runtime_s"], "wall_s": wall, "cpu_s": cpu}


def table(args) -> None:
    """One row per dome of ``--world``: the issue's figures beside the SLAM floor at the dome."""
    n = len(json.loads((Path(args.world) / "ground_truth" / "domes.json").read_text()))
    print(f"{'dome':>4} {'kept':>7} {'reg %':>6} {'centre cm':>9} {'max cm':>6} {'rot° med':>8} {'rot° max':>8} "
          f"{'scale %':>7} {'SLAM floor cm':>13} {'drift-removed cm':>16} {'CPU s':>6}")
    for k in range(n):
        r = synth(argparse.Namespace(**{**vars(args), "dome": k}))
        kept = f"{r['kept_of_truth']}/{r['truth_images']}"
        print(f"{k:>4} {kept:>7} {100 * r['registration_rate']:6.1f} {100 * r['centre_rmse_m']:9.2f} "
              f"{100 * r['centre_max_m']:6.1f} {r['rot_median_deg']:8.2f} {r['rot_max_deg']:8.2f} "
              f"{100 * r['scale_error']:7.2f} "
              f"{100 * r['slam_centre_rmse_m']:13.2f} {100 * r['drift_removed_centre_rmse_m']:16.2f} {r['cpu_s']:6.1f}",
              flush=True)
    print("kept: images in transforms.json (registered and consistent with SLAM) of the true dome images")
    print("target: ≥ 90 % registered; centre < 2 cm, rotation < 0.5°, scale error < 1 % (floor: the merged SLAM's own "
          "camera-centre error at the dome, which an alignment to it inherits)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("which", choices=["real", "synth"])
    ap.add_argument("--n", type=int, default=81, help="real: number of images")
    ap.add_argument("--max-image-size", type=int, default=500)
    ap.add_argument("--world", help="synth: an existing synthetic world folder")
    ap.add_argument("--width", type=int, default=192)
    ap.add_argument("--height", type=int, default=144)
    ap.add_argument("--merge", help="synth: a merge stage's output folder (align to its trajectories in M1)")
    ap.add_argument("--dome", default="0", help="synth: index in domes.json, or 'all' (needs --world)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cfg", default="{}", help='synth: SfmConfig overrides as JSON, e.g. \'{"colmap": {...}}\'')
    args = ap.parse_args()
    if args.which == "synth" and args.dome == "all":
        table(args)
        return
    out = real(args) if args.which == "real" else synth(args)
    targets = {"real": "report (no target): registration rate, RMSE / scene size, runtime on 2 cores",
               "synth": "≥ 90 % registered; centre < 0.02 m, rotation < 0.5°, scale error < 1 %"}
    print(json.dumps(out, indent=2))
    print("target:", targets[args.which])


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/sfm.py")
