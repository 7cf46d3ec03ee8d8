"""Dome windows of a synthetic world against its truth (issue target: every sapling, start/end within 2 s,
no false domes), automatic and from the given sapling positions.

    python benchmarks/domes.py --world DIR                 # each session in its own map frame
    python benchmarks/domes.py --world DIR --merge RUN/map/merge   # the merged trajectories in M1

Prints per dome the start/end error (s) and the centre error (m, in the frame of the trajectory), then
the counts, the worst error and the time.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from sapling_jax.io import read_session, read_trajectory
from sapling_jax.slam.domes import DomeConfig, find_domes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", required=True)
    ap.add_argument("--merge", help="a merge stage's output folder: use its trajectories/<session>.csv (in M1)")
    args = ap.parse_args()
    gt = Path(args.world) / "ground_truth"
    world = json.loads((gt / "world.json").read_text())
    truth = json.loads((gt / "domes.json").read_text())
    names = list(world["sessions"])
    for mode in ("auto", "given"):
        t0, errs, n_found, n_false, missing = time.perf_counter(), [], 0, 0, []
        for name in names:
            s = read_session(Path(args.world) / "sessions" / name)
            frame = names[0] if args.merge else name  # M1 is session 1's map
            T_M_W = np.asarray(world["sessions"][frame]["T_M_W"])
            traj = read_trajectory(Path(args.merge) / "trajectories" / f"{name}.csv") if args.merge else s.trajectory
            pos = {sp["id"]: (T_M_W @ np.r_[sp["position_W"], 1.0])[:3] for sp in world["saplings"]}
            domes = find_domes(traj, s.calibration, s.images, pos if mode == "given" else None, DomeConfig(),
                               session=name)
            n_found += len(domes)
            mine = [t for t in truth if t["session"] == name]
            used = set()
            for t in mine:
                hit = [k for k, d in enumerate(domes)
                       if min(d.t_end_ns, t["t_end_ns"]) > max(d.t_start_ns, t["t_start_ns"])]
                if len(hit) != 1:
                    missing.append((name, t["sapling_id"], len(hit)))
                    continue
                d = domes[hit[0]]
                used.add(hit[0])
                e0, e1 = (d.t_start_ns - t["t_start_ns"]) * 1e-9, (d.t_end_ns - t["t_end_ns"]) * 1e-9
                ec = float(np.linalg.norm(d.centre_M[:2] - pos[t["sapling_id"]][:2]))
                errs.append(max(abs(e0), abs(e1)))
                print(f"{mode:5s} {name} {t['sapling_id']}: start {e0:+.1f} s, end {e1:+.1f} s, centre {ec:.2f} m")
            n_false += len(domes) - len(used)
        print(f"{mode}: {n_found} domes for {len(truth)} true, {n_false} false, missed/split {missing}, "
              f"worst start/end error {max(errs, default=float('nan')):.1f} s (limit 2 s), "
              f"{time.perf_counter() - t0:.1f} s\n")


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/domes.py")
