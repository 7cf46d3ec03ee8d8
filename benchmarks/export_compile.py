"""JIT seconds per export when one process exports several trained runs (issue 6): the demo's 4 saplings.

Each run is exported as ``sapling-jax export`` would (``configs/export.yaml`` + overrides, e.g. ``method=density``)
but without the persistent compilation cache, so every program a run needs and the previous runs did not is
traced, lowered and compiled here; prints per run the wall and CPU seconds, the JIT seconds (trace + lower + XLA
compile, ``nerf.compile_log``) and the number of XLA compiles, the cloud's ``n_points`` and a digest of its
coordinates (the export must not change).

    python benchmarks/export_compile.py RUN1 RUN2 ... [method=density]

Measured 2026-12-13 on the shared 2-core machine (load 10-17: wall and JIT seconds inflated 3-8x), the demo's runs
s01-07, s01-08, s02-07, s02-08 (``/tmp/f13/demo_out/saplings/*/*/nerf``), ``method=density``. Before (6d35734,
the field static with its scene constants): 21, 20, 20, 20 XLA compiles per export, JIT 19.0, 13.7, 34.8, 28.9 s,
CPU 40.2, 35.7, 58.9, 65.3 s; after: 4, 0, 0, 0 compiles, JIT 44.3 (at a higher load), 0, 0, 0 s, CPU 39.6, 28.7,
51.6, 60.6 s; the clouds identical (8363, 380, 309, 0 points, same coordinate digests).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from experiments.export import export_cloud  # noqa: E402
from experiments.train import load_frames, split_frames  # noqa: E402
from sapling_jax.io import run_main  # noqa: E402
from sapling_jax.nerf.compile_log import CompileLog  # noqa: E402
from sapling_jax.nerf.data import scaled_frames  # noqa: E402
from sapling_jax.nerf.trained import load_trained  # noqa: E402


def digest(xyz: np.ndarray) -> str:
    return hashlib.sha1(np.ascontiguousarray(xyz, np.float64).tobytes()).hexdigest()[:12]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", help="nerf run directories (train.json, checkpoints/)")
    ap.add_argument("overrides", nargs="*", default=[], help="export.yaml overrides, e.g. method=density")
    args, extra = ap.parse_known_args()
    overrides = [a for a in args.runs if "=" in a] + args.overrides + extra
    runs = [a for a in args.runs if "=" not in a]
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose("export", overrides=["run=unused", "out=unused", *overrides])
    print(f"method={cfg.method}  run                                   wall s  CPU s  JIT s (XLA compiles)  "
          f"n_points  xyz digest")
    jit = []
    for run in runs:
        tf = load_trained(run)
        frames_train = None
        if cfg.method in ("depth", "both"):
            frames_train = scaled_frames(split_frames(load_frames(tf.cfg.data.path), int(tf.cfg.data.holdout_every))[0],
                                         int(tf.cfg.data.downscale))
        t0, c0 = time.perf_counter(), time.process_time()
        with CompileLog() as log:
            cloud = export_cloud(tf, cfg, frames_train)
        s = sum(log.total(p) for p in ("trace", "lower", "compile"))
        jit.append(s)
        print(f"{run[-40:]:>40} {time.perf_counter() - t0:7.1f} {time.process_time() - c0:6.1f} {s:7.1f} "
              f"({log.count('compile'):3d})  {len(cloud):9d}  {digest(cloud.xyz)}")
    print(f"JIT s per export: {', '.join(f'{s:.1f}' for s in jit)} (total {sum(jit):.1f})")


if __name__ == "__main__":
    run_main(main, "export_compile")
