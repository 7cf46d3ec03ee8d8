"""Training step cost with and without LiDAR line-of-sight supervision (issue 6), from finished runs' ``train.json``.

Train the same dome with the same seed and step count, without and with the LiDAR losses, e.g.

    sapling-jax train data.path=DEMO/saplings/s01/2026-07/sfm/transforms.json out=BASE nerf=cpu \
        train.max_steps=1000 train.max_seconds=100000 train.val_every=0
    sapling-jax train ... out=LIDAR nerf.lidar.session=DEMO/world/sessions/2026-07 \
        nerf.lidar.trajectory=DEMO/map/merge/trajectories/2026-07.csv nerf.loss.lidar_free=0.1
    python benchmarks/nerf_lidar.py BASE LIDAR [more runs]

Prints one JSON line per run: steps, beams in the box, ``ε``, and ms/step (wall and this process's CPU, all
threads) over the steady steps (from the first logged step, so the first step's compile is left out), with the
ratio to the first run given. On a shared machine the wall figure follows the load; the CPU figure less so.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sapling_jax.io import InputError, run_main  # noqa: E402
from sapling_jax.io.text import read_text  # noqa: E402


def step_cost(run: Path) -> dict:
    """ms/step (wall, CPU) between the first and last logged steps of ``run/train.json``."""
    path = run / "train.json"
    if not path.is_file():
        raise InputError(path, "not found (a finished sapling-jax train run)")
    d = json.loads(read_text(path))
    h = d.get("history") or []
    if len(h) < 2:
        raise InputError(path, "needs at least two logged steps (train.log_every below max_steps)")
    a, b = h[0], h[-1]
    n = b["step"] - a["step"]
    return {"run": str(run), "steps": d["steps"], "lidar_rays_in_box": d.get("lidar_rays_in_box", 0),
            "lidar_eps_m": d.get("lidar_eps"), "ms_per_step_wall": 1e3 * (b["seconds"] - a["seconds"]) / n,
            "ms_per_step_cpu": 1e3 * (b["cpu_seconds"] - a["cpu_seconds"]) / n,
            "loss_lidar_free": b.get("loss_lidar_free"), "final_psnr_batch": d.get("final_psnr_batch")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders; the first is the reference")
    args = ap.parse_args()
    rows = [step_cost(r) for r in args.runs]
    for r in rows:
        r["cpu_ratio_to_first"] = round(r["ms_per_step_cpu"] / rows[0]["ms_per_step_cpu"], 3)
        print(json.dumps(r))


if __name__ == "__main__":
    run_main(main, "nerf_lidar")
