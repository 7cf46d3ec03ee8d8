"""Speed of the evaluation metrics on real-sized inputs (CPU): PSNR, SSIM, LPIPS (alex, vgg), cloud metrics.

    python benchmarks/metrics.py [--repeat 3]

Prints milliseconds per call beside the image/cloud size. Inputs are a real llff_fern view (504×378)
when ../shared/data/real is present, else a random image of that size.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

from sapling_jax.eval.cloud_metrics import compare_clouds
from sapling_jax.eval.image_metrics import Lpips, psnr, ssim

FERN = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "llff_fern" / "images_8"


def image() -> np.ndarray:
    files = sorted(FERN.glob("*.png"))
    if files:
        import imageio.v3 as iio

        return iio.imread(files[0])[..., :3].astype(np.float32) / 255.0
    return np.random.default_rng(0).uniform(size=(378, 504, 3)).astype(np.float32)


def timed(fn, repeat: int) -> float:
    fn()  # warm-up (jit compile for LPIPS)
    t = time.perf_counter()
    for _ in range(repeat):
        fn()
    return 1e3 * (time.perf_counter() - t) / repeat


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    a = image()
    b = gaussian_filter(a, (1.5, 1.5, 0))
    h, w = a.shape[:2]
    print(f"image {w}×{h}")
    print(f"  psnr        {timed(lambda: psnr(b, a), args.repeat):8.1f} ms")
    print(f"  ssim        {timed(lambda: ssim(b, a), args.repeat):8.1f} ms")
    for net in ("alex", "vgg"):
        lp = Lpips(net)
        print(f"  lpips-{net:<5} {timed(lambda lp=lp: lp(b, a), args.repeat):8.1f} ms")
    rng = np.random.default_rng(0)
    for n in (10_000, 100_000):
        ref = rng.uniform(-1, 1, (n, 3))
        pred = ref + rng.normal(0, 0.01, ref.shape)
        ms = timed(lambda p=pred, r=ref: compare_clouds(p, r), args.repeat)
        print(f"  compare_clouds {n:>7} vs {n:>7} points {ms:8.1f} ms")


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/metrics.py")
