"""Exported NeRF cloud of a synthetic sapling against its truth (issue 6): accuracy / completeness / F-score at
1/2/5 cm vs the true surface (the sapling mesh, 200k uniform samples; both clouds above ground + 2 cm) and vs
the TLS scan inside the NeRF box, stem height vs true, thin-branch coverage (``eval.branch_coverage``:
length fraction of the true skeleton's <= 5 mm edges with a cloud point within 1 cm), the held-out views' PSNR,
and the true surface's recall at 2 cm in 10 cm height bands (where the crown is missing: ``recall_by_height``).

Train on the truth poses first (``ground_truth/saplings/<id>/<session>/transforms.json``), e.g.

    sapling-jax train data.path=WORLD/ground_truth/saplings/s01/2026-07/transforms.json out=RUN nerf=cpu \
        train.max_steps=600 train.val_every=0
    python benchmarks/nerf_export.py RUN WORLD s01 2026-07 [export.yaml overrides, e.g. multiview.min_views=0]

A demo run (``sapling-jax demo``: COLMAP poses aligned to the merged SLAM map ``M1``) is scored with the truth and
the TLS moved into ``M1`` by the true ``T_M_W`` of the session given with ``--map-session`` (as the pipeline places
its TLS reference; SLAM drift at the sapling stays in the figures), e.g.

    python benchmarks/nerf_export.py --map-session 2026-07 --no-psnr DEMO/saplings/s01/2026-08/nerf DEMO/world \
        s01 2026-08 ground=DEMO/map/merge/merged_map.ply

Prints one JSON line (``--save PLY`` also writes the exported cloud). The export runs as ``sapling-jax export``
would (configs/export.yaml + overrides).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from experiments.eval import render_view  # noqa: E402
from experiments.export import export_cloud, map_ground  # noqa: E402
from experiments.train import load_frames, split_frames  # noqa: E402
from sapling_jax.eval.branch_coverage import branch_coverage  # noqa: E402
from sapling_jax.eval.cloud_metrics import compare_clouds  # noqa: E402
from sapling_jax.eval.image_metrics import psnr  # noqa: E402
from sapling_jax.io import read_cloud, write_cloud  # noqa: E402
from sapling_jax.nerf.data import load_images, scaled_frames  # noqa: E402
from sapling_jax.nerf.export import to_frame  # noqa: E402
from sapling_jax.nerf.trained import load_trained  # noqa: E402
from sapling_jax.traits.height import stem_height  # noqa: E402

THRESHOLDS = (0.01, 0.02, 0.05)


def truth_surface(mesh_path: Path, n: int = 200_000) -> np.ndarray:
    import open3d as o3d

    o3d.utility.random.seed(0)
    return np.asarray(o3d.io.read_triangle_mesh(str(mesh_path)).sample_points_uniformly(n).points)


def held_out_psnr(tf, frames_test) -> float:
    """Mean PSNR of the held-out views (as ``sapling-jax eval`` renders them)."""
    ds = int(tf.cfg.data.downscale)
    images = load_images(frames_test, ds, bool(tf.cfg.data.white_background))
    views = scaled_frames(frames_test, ds)
    return float(np.mean([psnr(np.clip(render_view(tf, cam, T, 4096)["rgb"], 0, 1), gt)
                          for cam, T, gt in zip(views.cameras, views.T_frame_cam, images, strict=True)]))


def recall_by_height(cloud: np.ndarray, truth: np.ndarray, ground: float, tol: float = 0.02, band: float = 0.1
                     ) -> dict[str, float]:
    """Fraction of the true surface within ``tol`` of the cloud, per ``band`` of height above ``ground``."""
    from scipy.spatial import cKDTree

    d = cKDTree(cloud).query(truth, k=1)[0] if len(cloud) else np.full(len(truth), np.inf)
    h = truth[:, 2] - ground
    return {f"{b:.1f}": round(float(np.mean(d[(h >= b) & (h < b + band)] < tol)), 3)
            for b in np.arange(0.0, h.max(), band) if np.any((h >= b) & (h < b + band))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run")
    ap.add_argument("world")
    ap.add_argument("sapling")
    ap.add_argument("session")
    ap.add_argument("overrides", nargs="*", help="configs/export.yaml overrides k=v")
    ap.add_argument("--map-session", help="the cloud is in this session's SLAM map frame: truth moved by its T_M_W")
    ap.add_argument("--no-psnr", action="store_true", help="skip rendering the held-out views")
    ap.add_argument("--save", help="write the exported cloud (scored frame) to this PLY")
    args = ap.parse_args()
    run, world, sid, session, overrides = args.run, args.world, args.sapling, args.session, args.overrides
    gt = Path(world) / "ground_truth"
    world_json = json.loads((gt / "world.json").read_text())
    tj = json.loads((gt / "saplings" / sid / session / "transforms.json").read_text())
    season, off = tj["season"], np.asarray(tj["offset"])
    info = next(s for s in world_json["saplings"] if s["id"] == sid)
    T_M_W = np.eye(4) if args.map_session is None else np.asarray(world_json["sessions"][args.map_session]["T_M_W"])

    def to_m(xyz: np.ndarray) -> np.ndarray:
        return xyz @ T_M_W[:3, :3].T + T_M_W[:3, 3]

    ground = float(to_m(np.asarray(info["position_W"], np.float64)[None])[0, 2])
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose("export", overrides=[f"run={run}", "out=unused", *overrides])
    tf = load_trained(run)
    frames_train, frames_test = split_frames(load_frames(tf.cfg.data.path), int(tf.cfg.data.holdout_every))
    frames = scaled_frames(frames_train, int(tf.cfg.data.downscale))
    c0 = time.process_time()
    lidar_ground = None if cfg.get("ground") is None else map_ground(
        Path(cfg.ground), np.asarray(tf.summary["offset"], np.float64), tf.scene.aabb, float(cfg.ground_cell_m))[0]
    exported = to_frame(export_cloud(tf, cfg, frames, lidar_ground), np.asarray(tf.summary["offset"]))
    cpu = time.process_time() - c0
    if args.save:
        write_cloud(Path(args.save), exported)
    cloud = exported.xyz
    truth = to_m(truth_surface(gt / "saplings" / sid / season / "mesh.ply"))
    lo, hi = np.asarray(tj["aabb"][0]) + off, np.asarray(tj["aabb"][1]) + off
    tls = read_cloud(gt / "tls" / f"{sid}.las").xyz
    tls = to_m(tls[np.all((tls >= lo) & (tls <= hi), axis=1)])
    vs_truth = compare_clouds(cloud[cloud[:, 2] > ground + 0.02], truth[truth[:, 2] > ground + 0.02], THRESHOLDS)
    vs_tls = compare_clouds(cloud, tls, THRESHOLDS)
    g = json.loads((gt / "saplings" / sid / season / "graph.json").read_text())
    keys = [f"{m}@{t:g}" for t in THRESHOLDS for m in ("precision", "recall", "fscore")]
    print(json.dumps({
        "run": run, "overrides": overrides, "n_points": len(cloud), "export_cpu_s": round(cpu, 1),
        "psnr_held_out": round(held_out_psnr(tf, frames_test), 2) if len(frames_test) and not args.no_psnr else None,
        "steps": tf.summary["steps"], "train_cpu_s": tf.summary.get("train_cpu_seconds"),
        "truth": {k: round(vs_truth[k], 4) for k in ("accuracy_m", "completeness_m", *keys)},
        "tls": {k: round(vs_tls[k], 4) for k in ("accuracy_m", "completeness_m", *keys)},
        "height_m": round(stem_height(cloud).height_m, 3),
        "true_height_m": round(info["traits"][season]["height_m"], 3),
        "top_above_ground_m": round(float(cloud[:, 2].max()) - ground, 3),
        "recall_by_height": recall_by_height(cloud, truth[truth[:, 2] > ground + 0.02], ground),
        "thin_branch_coverage": round(branch_coverage(cloud, to_m(np.asarray(g["nodes_xyz"], np.float64)), g["edges"],
                                                      g["radius_m"])["coverage"], 3),
    }))


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/nerf_export.py")
