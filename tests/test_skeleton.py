"""Accurate skeleton: the pruning length (``height``: scale-normalised, the default; ``auto``: voxels) against
analytic branch counts."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from test_traits import TREE_BIFURCATIONS, analytic_tree

from sapling_jax.traits.measure import skeletonize

ACCURATE = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/traits/skeleton/accurate.yaml").read_text())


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
    with pytest.raises(ValueError, match="height"):
        skeletonize(cloud.xyz, ACCURATE)
