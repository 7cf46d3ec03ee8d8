"""NeRF throughput on a fixed synthetic scene (an exactly rendered sphere, 24 views of 64×64 px).

Prints, for the ``cpu`` config (or ``--config default``): compile time of the train step, steady-state
train samples/s for the split (grad; Adam) and the fused (grad+Adam) step — per wall second and per
CPU second of this process (all threads; the figure that survives a loaded shared machine) — render
rays/s, and the time to reach a held-out PSNR target. ``--quick``: the split step only. ``--data``: a
``transforms.json`` (e.g. a demo sapling) instead of the sphere. Runs on whatever JAX backend is present.
Peers (REFERENCES.md): pure-JAX hash grid on a 2-core CPU ≈ 0.1–0.4 M samples/s for a full train
step; instant-ngp ≈ 35 M samples/s on an RTX 3090-class GPU.

    python benchmarks/nerf_train.py [--config cpu] [--steps 100] [--psnr 25] [--quick] [--data transforms.json]

``--compile A/transforms.json B/transforms.json``: the demo's chain in one process (``sapling-jax train`` then
``sapling-jax eval`` per sapling, stage functions as ``sapling-jax demo`` calls them, ``nerf=cpu``,
``--steps`` steps) with a fresh persistent compilation cache: seconds spent tracing, lowering and compiling
per jitted function and stage, first vs second sapling, and each stage's wall and CPU seconds.

    python benchmarks/nerf_train.py --compile A/transforms.json B/transforms.json [--steps 30] [--coupling joint]

Measured 2026-12-13 on the shared 2-core machine (load average 12-16: wall seconds inflated 3-8x, CPU seconds
are the figures to compare), demo saplings s01 (41 training images, N_max 381) then s02 (48, N_max 458), 30
steps, fresh cache. Before (29dbd59): second sapling train 31.8 CPU s with 60.5 s of trace+lower+compile, eval
30.3 CPU s with 22.9 s; after: train 5.8 CPU s with nothing traced or compiled, eval 16.5 CPU s with 1.4 s
(one LPIPS read back from the cache); the whole chain 119.0 -> 91.5 CPU s; held-out PSNR 17.32 / 16.93 dB
before and after. In a second process (``--cache`` shared), another sapling's train read all 138 programs
back from the persistent cache: 4.0 s instead of 54.1 s of XLA compile, 9.9 instead of 30.1 CPU s.

``--coupling joint`` (same saplings s01-07 then s02-07, 30 steps, fresh cache; shared 2-core machine at load
12-17, so wall and JIT seconds are inflated 3-8x, CPU seconds are the figures to compare), 2026-12-13. Before
(6d35734, the plug-in's poses compiled into the step): second sapling train 41.9 CPU s, its train step traced and
compiled again (jit(loss_fn) 109.4 s, apply_update 6.8 s of XLA compile); after (the plug-in's arrays as padded
data): 12.0 CPU s, loss_fn/apply_update/occ_fn neither traced nor compiled (what is left, 49 compiles, are eager
one-op programs of the sapling's own host-side shapes); batch PSNR 16.86 / 16.56 dB and held-out 17.40 / 16.97 dB
before and after alike.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
from hydra import compose, initialize_config_dir

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sapling_jax.io import CameraModel, Frames  # noqa: E402
from sapling_jax.nerf.rays import pixel_directions  # noqa: E402
from sapling_jax.nerf.renderer import render_camera_rays  # noqa: E402
from sapling_jax.nerf.train import train  # noqa: E402
from tests.test_nerf_train import look_at, sphere_view  # noqa: E402


def scene(n: int = 24, size: int = 64) -> tuple[Frames, list[np.ndarray], Frames, list[np.ndarray]]:
    cam = CameraModel(size, size, 1.1 * size, 1.1 * size, size / 2, size / 2)
    poses = []
    for i in range(n + 3):
        a, el = 2 * np.pi * i / n + (0.37 if i >= n else 0.0), 0.2 + 0.5 * (i % 3) / 2
        poses.append(look_at(1.6 * np.array([np.cos(a) * np.cos(el), np.sin(a) * np.cos(el), np.sin(el)])))
    imgs = [sphere_view(cam, T)[0] for T in poses]
    mk = lambda P: Frames([f"view{i}.png" for i in range(len(P))], [cam] * len(P), np.stack(P),  # noqa: E731
                          aabb=np.array([[-0.5] * 3, [0.5] * 3]))
    return mk(poses[:n]), imgs[:n], mk(poses[n:]), imgs[n:]


def demo_scene(path: str) -> tuple[Frames, list[np.ndarray], Frames, list[np.ndarray]]:
    """The training and held-out views of a ``transforms.json`` (every 8th held out) and their images."""
    from experiments.train import load_frames, split_frames
    from sapling_jax.nerf.data import load_images

    frames, test = split_frames(load_frames(path), 8)
    return frames, load_images(frames, 1, False), test, load_images(test, 1, False)


SPHERE = ["nerf.model.background=white", "nerf.model.appearance_dim=0"]  # the sphere: white, one appearance


def cfg_for(config: str, out: str, *extra: str):
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        return compose("train", overrides=[f"nerf={config}", "data.path=unused", f"out={out}", *SPHERE,
                                           "train.tensorboard=false", "train.progress=false",
                                           "train.checkpoint_every=0", "train.log_every=10", *extra])


def held_out_psnr(res, frames, imgs) -> float:
    vals = []
    for cam, T, gt in zip(frames.cameras, frames.T_frame_cam, imgs, strict=True):
        out = render_camera_rays(res.model, res.params, T[:3, :3], T[:3, 3], pixel_directions(cam), res.grid,
                                 res.scene.eval_render())
        vals.append(-10 * np.log10(np.mean((np.clip(out["rgb"], 0, 1) - gt.reshape(-1, 3)) ** 2)))
    return float(np.mean(vals))


def compile_chain(paths: list[str], config: str, steps: int, cache: str | None = None, coupling: str = "loose"
                  ) -> None:
    """Train + eval of each sapling in turn in this process; compile seconds per stage and function. ``cache``: a
    persistent compilation cache folder kept between runs (another process's compiles), else a fresh one;
    ``coupling``: the train stage's ``coupling=`` (joint | slam_only need ``transforms_slam.json`` beside the data)."""
    import jax.experimental.compilation_cache.compilation_cache as cc

    from experiments.eval import _app as eval_app
    from experiments.train import _app as train_app
    from sapling_jax.nerf.compile_log import CompileLog

    train_fn, eval_fn = train_app().run, eval_app().run
    with tempfile.TemporaryDirectory() as tmp:
        cc.reset_cache()  # this run's cache only (empty): the first sapling compiles everything
        rows = []
        with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
            for i, path in enumerate(paths):
                run = Path(tmp) / f"s{i}"
                tcfg = compose("train", overrides=[f"nerf={config}", f"data.path={path}", f"out={run}",
                                                   f"train.max_steps={steps}", "train.val_every=0",
                                                   "train.checkpoint_every=500", "train.progress=false",
                                                   f"train.compile_cache={cache or tmp + '/xla'}",
                                                   f"coupling={coupling}"])
                ecfg = compose("eval", overrides=[f"run={run}", f"out={run}/eval", "orbit_frames=12"])
                for stage, fn, cfg, out in (("train", train_fn, tcfg, run), ("eval", eval_fn, ecfg, run / "eval")):
                    t0, c0 = time.perf_counter(), time.process_time()
                    with CompileLog() as log:
                        fn(cfg, out)
                    rows.append((i, stage, log, time.perf_counter() - t0, time.process_time() - c0))
    print("stage         wall s   CPU s   trace s  lower s  XLA compile s (n)  persistent cache hits/requests")
    for i, stage, log, wall, cpu in rows:
        print(f"s{i} {stage:<8} {wall:8.1f} {cpu:7.1f} {log.total('trace'):9.1f} {log.total('lower'):8.1f} "
              f"{log.total('compile'):9.1f} ({log.count('compile'):3d})      "
              f"{log.cache['hits']}/{log.cache['requests']}")
        top = sorted(log.seconds("compile").items(), key=lambda kv: -kv[1])[:4]
        print("      " + ", ".join(f"{k} {v:.1f} s" for k, v in top))
    for stage in ("train", "eval"):
        c = [r[2].total("compile") + r[2].total("lower") + r[2].total("trace") for r in rows if r[1] == stage]
        if len(c) > 1:
            print(f"{stage}: trace+lower+compile first sapling {c[0]:.1f} s, second {c[1]:.1f} s")
    print(f"all stages: JIT {sum(r[2].total('compile') + r[2].total('lower') + r[2].total('trace') for r in rows):.1f}"
          f" s of {sum(r[3] for r in rows):.1f} s wall ({sum(r[4] for r in rows):.1f} CPU s)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--compile", nargs="+", default=None, metavar="TRANSFORMS",
                    help="compile seconds of train+eval, sapling after sapling (the demo's chain)")
    ap.add_argument("--cache", default=None, help="--compile: persistent cache folder to keep (default: a fresh one)")
    ap.add_argument("--coupling", default="loose", help="--compile: the train stage's coupling (loose | joint | "
                    "slam_only)")
    ap.add_argument("--config", default="cpu")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--psnr", type=float, default=25.0)
    ap.add_argument("--max-seconds", type=float, default=120.0)
    ap.add_argument("--quick", action="store_true", help="split-step throughput only")
    ap.add_argument("--data", default=None, help="a transforms.json to train on instead of the sphere")
    a = ap.parse_args()
    if a.compile:
        return compile_chain(a.compile, a.config, a.steps, a.cache, a.coupling)
    print(f"backend {jax.default_backend()} ({jax.devices()[0].device_kind} x{jax.device_count()}), "
          f"config nerf={a.config}, repo {REPO}")
    frames, imgs, test, test_imgs = scene() if a.data is None else demo_scene(a.data)
    if a.data is not None:
        SPHERE.clear()  # the config's own background and appearance embedding
    with tempfile.TemporaryDirectory() as tmp:
        for fused in (False,) if a.quick else (False, True):
            t0 = time.perf_counter()
            warm = train(frames, cfg_for(a.config, tmp, "train.max_steps=2", f"train.fused_step={fused}",
                                         "nerf.sampler.adapt_rays=false"), tmp, images=imgs)
            compile_s = time.perf_counter() - t0
            res = train(frames, cfg_for(a.config, tmp, f"train.max_steps={a.steps}", f"train.fused_step={fused}",
                                        "nerf.sampler.adapt_rays=false"), tmp, images=imgs)
            steady = [h for h in res.history if h["step"] > 10]
            n = max(steady[-1]["step"] - steady[0]["step"], 1)
            dt = (steady[-1]["seconds"] - steady[0]["seconds"]) / n
            cpu_step = (steady[-1]["cpu_seconds"] - steady[0]["cpu_seconds"]) / n  # steady steps only
            spr = np.mean([h["samples_per_ray"] for h in steady])
            samples = min(spr * res.history[-1]["n_rays"], res.scene.render.budget)
            cpu = f", CPU {cpu_step * 1e3:.0f} ms/step = {samples / cpu_step / 1e6:.3f} M samples/CPU-s"
            print(f"{'fused' if fused else 'split'} step: first 2 steps (compile) {compile_s:.1f} s, "
                  f"{dt * 1e3:.0f} ms/step, {samples / dt / 1e6:.3f} M train samples/s (peer CPU 0.1-0.4, GPU 35)"
                  f"{cpu}, {samples:.0f} samples/step")
            del warm
        if a.quick:
            return
        t0 = time.perf_counter()
        held_out_psnr(res, test, test_imgs)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        held_out_psnr(res, test, test_imgs)
        rays = sum(c.width * c.height for c in test.cameras)
        print(f"render: {rays / (time.perf_counter() - t0) / 1e3:.1f} k rays/s (first call incl. compile "
              f"{first:.1f} s)")
        # time to PSNR: train in growing chunks of seconds, evaluating held-out views in between
        budget, spent, psnr = 10.0, 0.0, 0.0
        while spent < a.max_seconds:
            res = train(frames, cfg_for(a.config, tmp, "train.max_steps=100000", f"train.max_seconds={budget}",
                                        "train.seed=0"), tmp, images=imgs)
            spent = res.seconds
            psnr = held_out_psnr(res, test, test_imgs)
            print(f"  {res.steps} steps, {spent:.1f} s -> held-out PSNR {psnr:.2f} dB")
            if psnr >= a.psnr:
                break
            budget *= 2
        print(f"time to {a.psnr:g} dB held-out PSNR: {spent:.1f} s ({res.steps} steps)"
              if psnr >= a.psnr else f"did not reach {a.psnr:g} dB within {a.max_seconds:g} s (best {psnr:.2f})")


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/nerf_train.py")
