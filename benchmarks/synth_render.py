"""Synthetic-world sensor throughput: camera render time per megapixel and LiDAR rays per second.

Builds the ``demo`` preset's summer scene (terrain, trees, clutter, backdrop, two saplings) and times
(1) ``render`` (primary rays + shadow rays + procedural textures + noise) at two image sizes, reported
as seconds per megapixel, beside the raw open3d ``cast_rays`` rate for the same number of rays (the
ray-casting floor of any renderer on this scene); (2) one QT64-like revolution (64 × columns beams)
as rays per second, beside the Hesai QT64's own point rate (≈ 0.38 M points/s single return).

    python benchmarks/synth_render.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sapling_jax.synth.camera import make_light, make_rig, pixel_rays, render
from sapling_jax.synth.lidar import spinning_scan
from sapling_jax.synth.mesh import concat
from sapling_jax.synth.plot import BACKDROP, ground_z, make_plot, static_mesh
from sapling_jax.synth.sapling import SaplingSpec, grow_sapling, sapling_mesh
from sapling_jax.synth.scene import Scene
from sapling_jax.synth.world import load_preset

QT64_POINTS_PER_S = 384_000  # Hesai QT64 datasheet, single return


def _best(fn, repeats: int) -> tuple[float, float]:
    """Best wall time and best process CPU time of ``repeats`` calls (CPU time is what a shared,
    overloaded machine does not distort; open3d casts on several threads, so CPU ≥ wall when idle)."""
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return min(wall), min(cpu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    cfg = load_preset("demo")
    rng = np.random.default_rng(0)
    plot = make_plot(dict(cfg["plot"], n_saplings=2), rng)
    saps = [grow_sapling(f"s{k}", SaplingSpec(h), np.r_[xy, ground_z(plot.terrain, xy)], rng)
            for k, (xy, h) in enumerate(zip(plot.sapling_xy, cfg["saplings"]["heights_m"]))]
    parts = [static_mesh(plot, "summer", rng)] + [sapling_mesh(s, k + 1, rng) for k, s in enumerate(saps)]
    mesh = concat(parts)
    scene = Scene(mesh, no_shadow_instance=BACKDROP)
    light = make_light(50, 150)
    target = saps[0].position_W + [0, 0, 0.5]
    eye = target + [-1.3, 0.0, 0.4]
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], 1)
    T[:3, 3] = eye
    print(f"scene: {len(mesh):,} triangles; best of {args.repeats}")
    for w, h in ((192, 144), (640, 480)):
        cam = make_rig(w, h).cameras["cam0"]
        rays = pixel_rays(cam)
        def frame(cam=cam, rays=rays):
            return render(scene, cam, T, light, 1.0, 0.01, rng, rays)

        t, c = _best(frame, args.repeats)
        d = (rays @ T[:3, :3].T).reshape(-1, 3)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        t_cast, c_cast = _best(lambda d=d: scene.cast(T[:3, 3], d), args.repeats)
        mp = w * h / 1e6
        print(f"render {w}x{h}: {t / mp:6.2f} s/MP wall, {c / mp:6.2f} s/MP CPU ({t * 1e3:6.1f} ms/frame)   "
              f"peer: open3d cast_rays alone {t_cast / mp:5.2f} s/MP wall, {c_cast / mp:5.2f} s/MP CPU")
    for columns in (600, 1200):
        lcfg = dict(cfg["lidar"], columns=columns)
        T_l = np.eye(4)
        T_l[:3, 3] = saps[0].position_W + [-3.0, 0.0, 1.4]
        t, c = _best(lambda lcfg=lcfg, T_l=T_l: spinning_scan(scene, T_l, lcfg, rng), args.repeats)
        n = 64 * columns
        print(f"lidar 64x{columns}: {n / t / 1e6:5.2f} M rays/s wall, {n / c / 1e6:5.2f} M rays/CPU-s "
              f"({t * 1e3:6.1f} ms/revolution)   "
              f"peer: Hesai QT64 {QT64_POINTS_PER_S / 1e6:.2f} M points/s "
              f"(x{n / t / QT64_POINTS_PER_S:.1f} real time)")


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/synth_render.py")
