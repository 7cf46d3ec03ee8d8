"""Accurate skeleton against analytic trees: the pruning length (``height``: scale-normalised, the default;
``auto``: voxels), frozen linear points on a bare-twig cloud, node spacing, joined junctions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree
from test_traits import TREE, TREE_BIFURCATIONS, TREE_TOP, analytic_tree

from sapling_jax.traits.bifurcations import (
    Bifurcations,
    JunctionMatch,
    bifurcation_points,
    count_bifurcations,
    match_junctions,
)
from sapling_jax.traits.measure import skeletonize
from sapling_jax.traits.skeleton import LbcParams, linearity, stalled
from sapling_jax.traits.topology import TreeGraph

ACCURATE = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/traits/skeleton/accurate.yaml").read_text())
STALL = 0.02  # a stall-rule operating point measured in configs/traits/skeleton/accurate.yaml (off there)


def test_auto_pruning_is_voxels_times_the_voxel_used_and_counts_the_true_bifurcations():
    cloud = analytic_tree(spacing=0.005)
    auto = {**ACCURATE, "prune_length_m": "auto"}
    sk = skeletonize(cloud.xyz, auto)
    assert sk.prune_length_m == pytest.approx(ACCURATE["prune_voxels"] * sk.contraction.voxel_m)
    assert sk.prune_length_method.startswith("auto")
    assert sk.bifurcations.deg3 == TREE_BIFURCATIONS
    capped = skeletonize(cloud.xyz, {**auto, "max_points": 800})  # the cap grows the voxel ...
    assert capped.contraction.voxel_m > 1.25 * sk.contraction.voxel_m
    assert capped.prune_length_m == pytest.approx(ACCURATE["prune_voxels"] * capped.contraction.voxel_m)
    assert capped.bifurcations.deg3 == TREE_BIFURCATIONS  # ... and the pruning with it


def test_height_pruning_is_a_fraction_of_the_height_and_counts_the_true_bifurcations():
    cloud = analytic_tree(spacing=0.005)
    assert ACCURATE["prune_length_m"] == "height"
    height = float(cloud.xyz[:, 2].max() - cloud.xyz[:, 2].min())
    sk = skeletonize(cloud.xyz, ACCURATE, height_m=height)
    assert sk.prune_length_m == pytest.approx(ACCURATE["prune_height_fraction"] * height)
    assert sk.prune_length_method.startswith("height")
    assert sk.bifurcations.deg3 == TREE_BIFURCATIONS
    forks = np.array([[0, 0, 0.3], [0, 0, 0.55], [0, 0, 0.9]])  # where TREE's branches leave (analytic)
    # measured 2.7-3.4 cm up the stem: a branch's surface meets the 12 mm stem's above the axis point
    assert match_junctions(bifurcation_points(sk.tree, sk.join_m), forks, 0.04) == JunctionMatch(0, 0, 0)
    with pytest.raises(ValueError, match="height"):
        skeletonize(cloud.xyz, ACCURATE)


def wire_tree(spacing=0.006, noise=0.0015, seed=0) -> np.ndarray:
    """A bare-twig (winter-like) cloud: points along the axes of ``TREE`` every ``spacing`` m, Gaussian noise."""
    rng = np.random.default_rng(seed)
    parts = []
    for a, b, _ in TREE:
        a, b = np.asarray(a, float), np.asarray(b, float)
        s = rng.uniform(0, 1, max(int(np.linalg.norm(b - a) / spacing), 2))
        parts.append(a + s[:, None] * (b - a) + rng.normal(0, noise, (len(s), 3)))
    return np.vstack(parts)


def axis_coverage(points: np.ndarray, tol: float) -> float:
    """Share of the true axes (sampled every 5 mm) with a point within ``tol``."""
    samples = np.vstack([np.asarray(a, float) + t[:, None] * np.subtract(b, a) for a, b, _ in TREE
                         for t in [np.linspace(0, 1, int(np.linalg.norm(np.subtract(b, a)) / 0.005))]])
    d, _ = cKDTree(points).query(samples)
    return float(np.mean(d < tol))


def test_linear_points_are_frozen_so_a_bare_twig_cloud_keeps_its_axes_and_branch_points():
    xyz = wire_tree()
    assert linearity(np.c_[np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)], 10).min() > 0.999
    sk = skeletonize(xyz, ACCURATE, height_m=TREE_TOP)
    assert sk.contraction.n_frozen > 0.5 * len(sk.contraction.points)
    assert axis_coverage(sk.contraction.contracted, 0.01) > 0.9 * axis_coverage(sk.contraction.points, 0.01)
    assert sk.bifurcations.deg3 == TREE_BIFURCATIONS and sk.bifurcations.sum == TREE_BIFURCATIONS
    plain = skeletonize(xyz, {**ACCURATE, "linear_freeze": None}, height_m=TREE_TOP)  # PC-Skeletor: collapses
    assert axis_coverage(plain.contraction.contracted, 0.01) < 0.5
    # node spacing follows the voxel: about one node per 1.5 voxels of axis
    axis_m = sum(np.linalg.norm(np.subtract(b, a)) for a, b, _ in TREE)
    assert 0.5 < len(sk.tree.nodes) * ACCURATE["node_voxels"] * sk.contraction.voxel_m / axis_m < 1.5


def test_junctions_closer_than_the_join_length_are_one_branch_point():
    # 0 → 1 → 2 → 3 up the stem; laterals 4 (from 1) and 5 (from 2); nodes 1 and 2 are 1 cm apart
    nodes = np.array([[0, 0, 0], [0, 0, 0.1], [0, 0, 0.11], [0, 0, 0.3], [0.1, 0, 0.1], [-0.1, 0, 0.11]], float)
    tree = TreeGraph(nodes, np.array([-1, 0, 1, 2, 1, 2]), 0)
    assert count_bifurcations(tree) == Bifurcations(2, 2, 3)
    assert count_bifurcations(tree, join_m=0.005) == Bifurcations(2, 2, 3)
    assert count_bifurcations(tree, join_m=0.016) == Bifurcations(1, 2, 3)  # Σ(deg − 2) is unchanged
    np.testing.assert_allclose(bifurcation_points(tree, 0.016), [[0, 0, 0.105]])
    np.testing.assert_allclose(bifurcation_points(tree), nodes[[1, 2]])
    # unjoined, both junctions sit on the one true fork: one split; a far true node is missed, a far point false
    assert match_junctions(bifurcation_points(tree), [[0, 0, 0.105]], 0.02) == JunctionMatch(1, 0, 0)
    assert match_junctions(bifurcation_points(tree, 0.016), [[0, 0, 0.105], [0, 0, 0.25]], 0.02) == JunctionMatch(
        0, 0, 1)
    assert match_junctions([[0, 0, 0.105], [0.5, 0, 0]], [[0, 0, 0.1]], 0.02) == JunctionMatch(0, 1, 0)
    assert match_junctions(np.zeros((0, 3)), [[0, 0, 0.1]], 0.02) == JunctionMatch(0, 0, 1)


def test_stall_rule_matches_stalled_ratio_sequences():
    p = LbcParams(stall_ratio=0.05, stall_window=3)
    assert not stalled([1.0, 0.5, 0.45], p)  # fewer iterations than the window
    assert not stalled([1.0, 0.5, 0.3, 0.2, 0.15], p)  # 0.15 < 0.95 x 0.5: still contracting
    assert stalled([1.0, 0.2, 0.199, 0.198, 0.197], p)  # 0.197 > 0.95 x 0.2
    assert not stalled([1.0, 0.2, 0.199, 0.198, 0.197], LbcParams())  # off by default (PC-Skeletor)


@pytest.mark.parametrize("seed", [0, 1])
def test_stall_rule_stops_a_bare_sapling_early_with_the_exact_rule_bifurcations(seed):
    """Synthetic 0.6 m winter sapling: the mass ratio levels off far above the termination ratio (most points
    frozen), so the exact rule runs all ``max_iterations``; the stall rule stops after fewer and still counts
    the truth's bifurcations within the exact rule's tolerance (test_bifurcations_sparse: Σ ±25 %)."""
    from test_bifurcations_sparse import SaplingSpec, truth_cloud

    xyz, truth = truth_cloud(SaplingSpec(height_m=0.6), "winter", seed, 18_000.0)
    exact = skeletonize(xyz, {**ACCURATE, "stall_ratio": None}, height_m=truth["height_m"])
    fast = skeletonize(xyz, {**ACCURATE, "stall_ratio": STALL}, height_m=truth["height_m"])
    assert exact.contraction.iterations == ACCURATE["max_iterations"]
    assert fast.contraction.iterations < exact.contraction.iterations
    for sk in (exact, fast):
        assert abs(sk.bifurcations.sum - truth["bifurcations_sum"]) <= 0.25 * truth["bifurcations_sum"]
        assert abs(sk.bifurcations.deg3 - truth["bifurcations_deg3"]) <= 0.25 * truth["bifurcations_deg3"]


def test_stall_rule_keeps_the_analytic_tube_tree_bifurcations():
    cloud = analytic_tree(spacing=0.005)
    sk = skeletonize(cloud.xyz, {**ACCURATE, "stall_ratio": STALL}, height_m=TREE_TOP)
    assert sk.bifurcations.deg3 == TREE_BIFURCATIONS and sk.bifurcations.sum == TREE_BIFURCATIONS


def test_one_ring_laplacian_contracts_the_analytic_tree_to_its_bifurcations_and_a_bad_name_is_refused():
    cloud = analytic_tree(spacing=0.005)
    height = float(np.ptp(cloud.xyz[:, 2]))
    sk = skeletonize(cloud.xyz, {**ACCURATE, "laplacian": "one_ring", "n_neighbors": 16}, height_m=height)
    assert sk.contraction.mass_ratio <= ACCURATE["termination_ratio"]  # collapsed, not stopped by max_iterations
    assert sk.bifurcations.deg3 == TREE_BIFURCATIONS
    with pytest.raises(ValueError, match="one_ring"):
        skeletonize(cloud.xyz, {**ACCURATE, "laplacian": "cotan"}, height_m=height)


def test_height_pruning_length_is_capped_at_prune_max_m():
    from sapling_jax.traits.measure import prune_length

    assert prune_length("height", 4.0, 0.008, 2.5, 0.02)[0] == pytest.approx(0.05)
    length, method = prune_length("height", 4.0, 0.008, 2.5, 0.02, max_m=0.04)
    assert length == 0.04 and "capped at 0.04 m" in method
    assert prune_length("height", 4.0, 0.008, 0.9, 0.02, max_m=0.04)[0] == pytest.approx(0.018)  # under the cap
