"""Accurate skeleton with the data-derived ("auto") pruning length, against analytic branch counts."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from test_traits import TREE_BIFURCATIONS, analytic_tree

from sapling_jax.traits.measure import skeletonize

ACCURATE = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/traits/skeleton/accurate.yaml").read_text())


def test_auto_pruning_is_voxels_times_the_voxel_used_and_counts_the_true_bifurcations():
    cloud = analytic_tree(spacing=0.005)
    sk = skeletonize(cloud.xyz, ACCURATE)
    assert ACCURATE["prune_length_m"] == "auto"
    assert sk.prune_length_m == pytest.approx(ACCURATE["prune_voxels"] * sk.contraction.voxel_m)
    assert sk.prune_length_method.startswith("auto")
    assert sk.bifurcations.deg3 == TREE_BIFURCATIONS
    capped = skeletonize(cloud.xyz, {**ACCURATE, "max_points": 800})  # the cap grows the voxel ...
    assert capped.contraction.voxel_m > 1.25 * sk.contraction.voxel_m
    assert capped.prune_length_m == pytest.approx(ACCURATE["prune_voxels"] * capped.contraction.voxel_m)
    assert capped.bifurcations.deg3 == TREE_BIFURCATIONS  # ... and the pruning with it
