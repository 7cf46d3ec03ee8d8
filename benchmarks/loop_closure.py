"""Loop-closure precision / recall on a synthetic world (Wild-Places protocol: a revisit is a true pair
within 3 m; Recall@1 and the precision–recall curve of Scan Context over its distance threshold, then
the verified loops of the full merge).

    python benchmarks/loop_closure.py --world DIR   # a `sapling-jax synth` world (default: demo in a tmp dir)
    python benchmarks/loop_closure.py --world DIR --unlevelled   # descriptors in the (pitched) base frame

Prints, per Scan Context threshold, the candidates' precision and recall, F1max and Recall@1, and for
the merge (ICP gates + consistency + robust graph) the accepted loops' precision (the false-loop count).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from sapling_jax.geometry import interpolate_poses, se3_inverse
from sapling_jax.io import read_cloud, read_session, read_trajectory
from sapling_jax.slam.keyframes import from_session
from sapling_jax.slam.merge import MergeConfig, merge_sessions
from sapling_jax.slam.scan_context import ScanContextConfig, ScanContextDatabase, levelling, scan_context


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", type=Path, default=None)
    ap.add_argument("--preset", default="demo")
    ap.add_argument("--revisit-m", type=float, default=3.0)
    ap.add_argument("--max-candidates", type=int, default=30)
    ap.add_argument("--unlevelled", action="store_true", help="Scan Context without the SLAM roll/pitch levelling")
    args = ap.parse_args()
    world = args.world
    if world is None:
        from sapling_jax.synth.world import synthesize

        world = Path(tempfile.mkdtemp()) / args.preset
        synthesize(args.preset, world, seed=0)
    meta = json.loads((world / "ground_truth" / "world.json").read_text())
    names = list(meta["sessions"])
    scans = [from_session(read_session(world / "sessions" / n), read_cloud) for n in names]
    # true base positions in W of every keyframe
    p_W = []
    for n, s in zip(names, scans, strict=True):
        gt = read_trajectory(world / "ground_truth" / "trajectories" / f"{n}.tum")
        p_W.append(interpolate_poses(gt.t_ns, gt.T, s.trajectory.t_ns)[0][:, :3, 3])
    # the merge stage's configuration (configs/slam/default.yaml)
    cfg = MergeConfig.from_mapping(OmegaConf.load(Path(__file__).resolve().parents[1] / "configs/slam/default.yaml"))
    cfg.progress = False
    sc_cfg = ScanContextConfig(max_range_m=40.0)
    t0 = time.perf_counter()
    def level(s, i):
        return np.eye(3) if args.unlevelled else levelling(s.trajectory.T[i])

    desc = [np.stack([scan_context(s.submap(i, cfg.submap_neighbours, cfg.submap_voxel_m) @ level(s, i).T, sc_cfg)
                      for i in range(len(s))]) for s in scans]
    t_desc = (time.perf_counter() - t0) / sum(len(s) for s in scans)
    db = ScanContextDatabase(desc[0], sc_cfg)
    dist, ok, has_true = [], [], []
    for k in range(1, len(scans)):
        for q in range(len(scans[k])):
            i, d, _ = db.query(desc[k][q])[0]
            gap = np.linalg.norm(p_W[0][:, :2] - p_W[k][q, :2], axis=1)
            dist.append(d)
            ok.append(gap[i] <= args.revisit_m)
            has_true.append(gap.min() <= args.revisit_m)
    dist, ok, has_true = map(np.asarray, (dist, ok, has_true))
    print(f"world {world.name}: sessions {names}, keyframes {[len(s) for s in scans]}, "
          f"queries with a true revisit (≤ {args.revisit_m} m): {has_true.sum()}/{len(has_true)}; "
          f"descriptor {t_desc * 1e3:.1f} ms/keyframe")
    print(f"Recall@1 (top match is a true revisit, over queries that have one): {ok[has_true].mean():.3f}")
    print(" threshold  candidates  precision  recall    F1")
    f1max = 0.0
    for th in (0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.5):
        sel = dist <= th
        tp = int((sel & ok).sum())
        prec = tp / max(sel.sum(), 1)
        rec = tp / max(has_true.sum(), 1)
        f1 = 2 * prec * rec / max(prec + rec, 1e-12)
        f1max = max(f1max, f1)
        print(f"  {th:8.2f}  {int(sel.sum()):10d}  {prec:9.3f}  {rec:6.3f}  {f1:5.3f}")
    print(f"F1max (Scan Context alone) {f1max:.3f}")
    cfg.loops.max_candidates_per_pair = args.max_candidates
    t0 = time.perf_counter()
    res = merge_sessions(scans, cfg)
    T_W = np.concatenate([interpolate_poses(read_trajectory(world / "ground_truth" / "trajectories" / f"{n}.tum").t_ns,
                                            read_trajectory(world / "ground_truth" / "trajectories" / f"{n}.tum").T,
                                            s.trajectory.t_ns)[0] for n, s in zip(names, scans, strict=True)])
    false = 0
    for lp in res.loops_accepted:
        E = se3_inverse(lp.T_t_s) @ se3_inverse(T_W[lp.t]) @ T_W[lp.s]
        false += int(np.linalg.norm(E[:3, 3]) > 0.3)
    ver = [lp for lp in res.loops if lp.reason == "verified" or lp.accepted]
    print(f"merge ({time.perf_counter() - t0:.0f} s): candidates {res.n_candidates}, verified {len(res.loops)}, "
          f"accepted {len(res.loops_accepted)}, rejected {len(res.loops_rejected)}, accepted false loops (> 0.3 m from "
          f"truth) {false} → precision {1 - false / max(len(res.loops_accepted), 1):.3f} (peer: zero false loops); "
          f"passed the ICP gates {len(ver)}")


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/loop_closure.py")
