"""The accurate skeleton's faster Laplacian paths on the analytic tube tree (``tests/test_traits.py``): the
one-ring Laplacian with signed cotangent weights keeps the forks where they are (the clipped default slides the
laterals along their thin tubes, ``configs/traits/skeleton/accurate.yaml``); the timing wrapper of
``benchmarks/traits.py speed`` counts the builds and solves of the contraction."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import yaml
from test_traits import TREE_BIFURCATIONS, analytic_tree

from sapling_jax.traits import skeleton
from sapling_jax.traits.bifurcations import JunctionMatch, bifurcation_points, match_junctions
from sapling_jax.traits.measure import skeletonize

REPO = Path(__file__).resolve().parents[1]
ACCURATE = yaml.safe_load((REPO / "configs/traits/skeleton/accurate.yaml").read_text())
FORKS = np.array([[0, 0, 0.3], [0, 0, 0.55], [0, 0, 0.9]])  # where the tube tree's laterals leave the stem


def test_signed_one_ring_contracts_the_tube_tree_onto_its_forks():
    cloud = analytic_tree(spacing=0.005)
    height = float(np.ptp(cloud.xyz[:, 2]))
    sk = skeletonize(cloud.xyz, {**ACCURATE, "laplacian": "one_ring", "n_neighbors": 16, "nonnegative": False},
                     height_m=height)
    assert sk.bifurcations.deg3 == TREE_BIFURCATIONS
    junctions = bifurcation_points(sk.tree, sk.join_m)
    assert match_junctions(junctions, FORKS, 0.04) == JunctionMatch(0, 0, 0)  # measured 1.4-2.2 cm up the stem


def test_speed_benchmark_times_every_build_and_solve_of_the_contraction(monkeypatch):
    spec = importlib.util.spec_from_file_location("bench_traits", REPO / "benchmarks/traits.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    for name in ("laplacian_of", "_solve"):
        monkeypatch.setattr(skeleton, name, getattr(skeleton, name))  # restored after the test
    spent = bench._time_calls(skeleton, ("laplacian_of", "_solve"))
    calls = {"laplacian_of": 0, "_solve": 0}
    for name in calls:
        inner = getattr(skeleton, name)

        def counted(*a, _f=inner, _name=name, **k):
            calls[_name] += 1
            return _f(*a, **k)
        monkeypatch.setattr(skeleton, name, counted)
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 2 * np.pi, 600)
    xyz = np.c_[0.02 * np.cos(t), 0.02 * np.sin(t), rng.uniform(0, 0.3, 600)]  # a 2 cm tube, 30 cm long
    c = skeleton.contract(xyz, skeleton.LbcParams(max_iterations=3, down_sample=0.01))
    assert calls == {"laplacian_of": c.iterations + 1, "_solve": c.iterations}  # one build before the first step
    assert spent["laplacian_of"] > 0 and spent["_solve"] > 0


def voxel_means_reference(xyz: np.ndarray, voxel: float) -> np.ndarray:
    """Per occupied voxel (lexicographic order of its integer key) the mean of its points, by a dict."""
    groups: dict[tuple, list] = {}
    for p, key in zip(xyz, map(tuple, np.floor((xyz - xyz.min(axis=0)) / voxel).astype(np.int64))):
        groups.setdefault(key, []).append(p)
    return np.array([np.mean(groups[key], axis=0) for key in sorted(groups)])


def test_voxel_down_sample_is_the_voxel_means_also_beyond_one_int64_key():
    rng = np.random.default_rng(0)
    xyz = rng.normal(0, 0.1, (3000, 3)) + [500_000.0, 4_000_000.0, 300.0]  # UTM-like offsets
    np.testing.assert_allclose(skeleton.voxel_down_sample(xyz, 0.02), voxel_means_reference(xyz, 0.02), atol=1e-9)
    far = np.vstack([xyz[:200], [[xyz[0, 0] + 1e6, xyz[0, 1] - 1e6, xyz[0, 2] + 1e6]]])  # 1e8^3 voxels of 1 cm
    np.testing.assert_allclose(skeleton.voxel_down_sample(far, 0.01), voxel_means_reference(far, 0.01), atol=1e-9)


def test_morton_order_is_a_permutation_along_a_z_curve_and_keeps_the_tube_tree_forks():
    rng = np.random.default_rng(0)
    xyz = rng.uniform(0, 1, (4000, 3))
    order = skeleton.morton_order(xyz)
    assert np.array_equal(np.sort(order), np.arange(len(xyz)))
    # consecutive points lie close: a 2^10 Z-curve over 4000 uniform points steps a median ~0.1 of the cube
    step = np.linalg.norm(np.diff(xyz[order], axis=0), axis=1)
    assert np.median(step) < 0.3 * np.median(np.linalg.norm(np.diff(xyz, axis=0), axis=1))
    cloud = analytic_tree(spacing=0.005)
    height = float(np.ptp(cloud.xyz[:, 2]))
    sk = skeletonize(cloud.xyz, {**ACCURATE, "point_order": "morton"}, height_m=height)
    assert sk.bifurcations.deg3 == TREE_BIFURCATIONS
    assert match_junctions(bifurcation_points(sk.tree, sk.join_m), FORKS, 0.04) == JunctionMatch(0, 0, 0)
    c = sk.contraction  # contracted[i] is points[i]'s: the order is undone
    assert np.median(np.linalg.norm(c.contracted - c.points, axis=1)) < 0.02
    try:
        skeletonize(cloud.xyz, {**ACCURATE, "point_order": "hilbert"}, height_m=height)
    except ValueError as e:
        assert "point_order" in str(e)
    else:
        raise AssertionError("an unknown point_order was accepted")
