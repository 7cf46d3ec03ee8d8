"""Tiled robust Laplacian (``tiles``: slabs built in worker processes) against the one-piece build, and the
contraction on it against the one-piece contraction and the analytic / synthetic truth."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_traits import TREE_BIFURCATIONS, TREE_TOP, analytic_tree

from sapling_jax.traits.measure import skeletonize
from sapling_jax.traits.skeleton import LbcParams, _laplacian, sample_for_contraction, tile_sets

ACCURATE = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/traits/skeleton/accurate.yaml").read_text())
K = 30


@pytest.fixture(scope="module")
def leafy_points() -> np.ndarray:
    """The analytic tree with leaves, voxel-sampled and scaled as the contraction sees it (≈ 2.2k points)."""
    P, _ = sample_for_contraction(analytic_tree(spacing=0.004, leaves=True).xyz, LbcParams())
    return (P - P.mean(axis=0)) * 1.6 / np.linalg.norm(np.ptp(P, axis=0))


def worker_pool(tiles: int) -> ProcessPoolExecutor:
    """Workers for the slabs. Spawned, not forked as ``skeleton._pool`` does: in a test session JAX may already
    be loaded by another test module, and ``_pool`` then (rightly) gives no pool at all."""
    return ProcessPoolExecutor(max_workers=tiles - 1, mp_context=get_context("spawn"))


def row_error(A, B) -> np.ndarray:
    """Σ_j |A_ij − B_ij| / Σ_j |B_ij| per row."""
    return np.asarray(abs(A - B).sum(axis=1)).ravel() / np.asarray(abs(B).sum(axis=1)).ravel()


def test_slabs_partition_the_points_and_their_margins_hold_the_knn_of_their_points(leafy_points):
    from scipy.spatial import cKDTree

    sets = tile_sets(leafy_points, 3, K, rings=1)
    owner = np.concatenate([ext[inner] for ext, inner, _ in sets])
    assert np.array_equal(np.sort(owner), np.arange(len(leafy_points)))  # each point inner in exactly one slab
    assert max(inner.sum() for _, inner, _ in sets) - min(inner.sum() for _, inner, _ in sets) <= 1
    nn = cKDTree(leafy_points).query(leafy_points, k=K + 1)[1]
    for ext, inner, factor in sets:
        assert np.isin(nn[ext[inner]], ext).all()
        assert 0.5 < factor < 2.0


@pytest.mark.parametrize("tiles", [2, 4])
def test_tiled_laplacian_equals_the_one_piece_build(leafy_points, tiles):
    L, m = _laplacian(leafy_points, K)
    pool = worker_pool(tiles)
    try:
        Lt, mt = _laplacian(leafy_points, K, tiles=tiles, pool=pool)
        L0, _ = _laplacian(leafy_points, K, tiles=tiles, pool=pool, rings=0)
    finally:
        pool.shutdown()
    assert abs(Lt - Lt.T).max() == 0.0
    assert np.abs(np.asarray(Lt.sum(axis=1))).max() < 1e-12 * abs(L).max()
    # what remains is the mollification (δ = 10⁻⁵ × the mean edge length, estimated per slab): below 10⁻³
    assert row_error(Lt, L).max() < 1e-3
    assert np.max(np.abs(mt - m) / m) < 1e-2
    # without the margin the rows at the cuts are wrong: the margin is what makes the slabs agree
    assert row_error(L0, L).max() > 1e-2


def test_in_process_slabs_equal_the_pooled_slabs(leafy_points):
    pool = worker_pool(2)
    try:
        Lp, mp = _laplacian(leafy_points, K, tiles=2, pool=pool)
    finally:
        pool.shutdown()
    Ls, ms = _laplacian(leafy_points, K, tiles=2, pool=None)
    assert abs(Lp - Ls).max() == 0.0 and np.array_equal(mp, ms)


@pytest.mark.parametrize("leaves", [False, True])
def test_tiled_contraction_keeps_the_one_piece_positions_and_the_analytic_bifurcations(leaves):
    """Analytic 3-bifurcation tube tree (bare / leafy): the one-piece path counts all 3; the tiled path too,
    and its contracted points lie where the one-piece path puts them (median < 0.1 voxel, 85 % within ½ voxel;
    the build itself is not order-invariant on a collapsing cloud, so a few points end elsewhere)."""
    xyz = analytic_tree(spacing=0.004 if leaves else 0.005, leaves=leaves).xyz
    exact = skeletonize(xyz, {**ACCURATE, "tiles": 1}, height_m=TREE_TOP)
    fast = skeletonize(xyz, {**ACCURATE, "tiles": 2, "tile_min_points": 0}, height_m=TREE_TOP)
    for sk in (exact, fast):
        assert sk.bifurcations.deg3 == TREE_BIFURCATIONS and sk.bifurcations.sum == TREE_BIFURCATIONS
    assert np.array_equal(exact.contraction.points, fast.contraction.points)
    d = np.linalg.norm(exact.contraction.contracted - fast.contraction.contracted, axis=1) / exact.contraction.voxel_m
    assert np.median(d) < 0.1 and np.mean(d < 0.5) > 0.85
    assert abs(fast.contraction.iterations - exact.contraction.iterations) <= 1


def test_tiled_contraction_of_bare_winter_saplings_within_the_exact_tolerance():
    """Synthetic 0.6 m winter saplings (test_bifurcations_sparse's clouds): both paths within the ±25 % that the
    one-piece path meets there."""
    from test_bifurcations_sparse import SaplingSpec, truth_cloud

    for seed in (0, 1):
        xyz, truth = truth_cloud(SaplingSpec(height_m=0.6), "winter", seed, 18_000.0)
        for tiles in (1, 2):
            b = skeletonize(xyz, {**ACCURATE, "tiles": tiles, "tile_min_points": 0},
                           height_m=truth["height_m"]).bifurcations
            assert abs(b.deg3 - truth["bifurcations_deg3"]) <= 0.25 * truth["bifurcations_deg3"]
            assert abs(b.sum - truth["bifurcations_sum"]) <= 0.25 * truth["bifurcations_sum"]


def test_small_clouds_are_built_in_one_piece():
    """Below ``tile_min_points`` per slab the process round trips cost more than the second core saves: the
    tiled setting then runs the one-piece build, bit for bit."""
    xyz = analytic_tree(spacing=0.005).xyz
    one = skeletonize(xyz, {**ACCURATE, "tiles": 1}, height_m=TREE_TOP).contraction
    small = skeletonize(xyz, {**ACCURATE, "tiles": 2, "tile_min_points": len(one.points)}, height_m=TREE_TOP)
    assert np.array_equal(small.contraction.contracted, one.contracted)
