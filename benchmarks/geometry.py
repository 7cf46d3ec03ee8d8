"""Geometry / trajectory-metric speeds beside evo (the peer): ``python benchmarks/geometry.py``.

Prints wall times (best of a few runs) for Umeyama, RANSAC-Umeyama, ATE on KITTI 00 (4541 poses)
versus evo's ``umeyama_alignment`` + APE, and batched JAX exp/log throughput on the default device.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np

from sapling_jax.eval import ate
from sapling_jax.geometry import robust_umeyama, sim3_matrix, umeyama
from sapling_jax.io.trajectory import Trajectory

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "evo_testdata"


def best_of(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    rng = np.random.default_rng(0)
    n = 100_000
    src = rng.normal(size=(n, 3))
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    S = sim3_matrix(1.3, Q * np.sign(np.linalg.det(Q)), [1.0, 2.0, 3.0])
    dst = src @ S[:3, :3].T + S[:3, 3]
    print(f"umeyama, {n} points:            {best_of(lambda: umeyama(src, dst)) * 1e3:8.2f} ms")
    try:
        from evo.core.geometry import umeyama_alignment

        t = best_of(lambda: umeyama_alignment(src.T, dst.T, True))
        print(f"  evo umeyama_alignment:          {t * 1e3:8.2f} ms")
    except ImportError:
        print("  evo not installed (dev extra): no peer figure")

    m = 10_000
    noisy = dst[:m] + rng.normal(scale=0.01, size=(m, 3))
    bad = rng.permutation(m)[: m * 3 // 10]
    noisy[bad] += rng.uniform(1, 10, size=(len(bad), 3))
    t = best_of(lambda: robust_umeyama(src[:m], noisy, threshold=0.05), repeat=3)
    print(f"robust_umeyama, {m} pts, 30% out: {t * 1e3:8.2f} ms")

    if DATA.exists():
        from evo.core import metrics
        from evo.tools import file_interface

        est = file_interface.read_kitti_poses_file(DATA / "KITTI_00_ORB.txt")
        ref = file_interface.read_kitti_poses_file(DATA / "KITTI_00_gt.txt")
        ours_e = Trajectory(np.arange(est.num_poses), np.array(est.poses_se3))
        ours_r = Trajectory(np.arange(ref.num_poses), np.array(ref.poses_se3))

        def evo_ape():
            e = copy.deepcopy(est)
            e.align(ref, correct_scale=True)
            ape = metrics.APE(metrics.PoseRelation.translation_part)
            ape.process_data((ref, e))
            return ape.get_statistic(metrics.StatisticsType.rmse)

        r_ours = ate(ours_e, ours_r, align="sim3", max_dt_s=None)["rmse_m"]
        t = best_of(lambda: ate(ours_e, ours_r, max_dt_s=None))
        print(f"ATE sim3 KITTI 00 ({est.num_poses} poses):  {t * 1e3:8.2f} ms  rmse {r_ours:.9f} m")
        print(f"  evo align + APE:                {best_of(evo_ape) * 1e3:8.2f} ms  rmse {evo_ape():.9f} m")
    else:
        print(f"no real data at {DATA}: ATE figure skipped")

    import jax

    from sapling_jax.geometry import lie_jax as lj

    b = 1_000_000
    xi = jax.numpy.asarray(rng.normal(size=(b, 7)).astype(np.float32) * 0.3)
    f = jax.jit(lambda x: lj.sim3_log(lj.sim3_exp(x)))
    f(xi).block_until_ready()
    t = best_of(lambda: f(xi).block_until_ready(), repeat=3)
    print(f"JAX sim3 log(exp(xi)) float32 on {jax.devices()[0].platform}: {b / t / 1e6:8.2f} M/s ({b} batch)")


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/geometry.py")
