"""Leaf/wood rules against the truth labels of synthetic saplings (``sapling_jax.synth.sapling``)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from test_traits import polyline

from sapling_jax.synth.mesh import sample_surface
from sapling_jax.synth.sapling import SaplingSpec, grow_sapling, sapling_mesh, season_variant
from sapling_jax.traits.measure import skeletonize
from sapling_jax.traits.segmentation import segment_leaves, segment_subtrees, subtree_reach, wood_scores
from sapling_jax.traits.topology import build_tree

SUBTREE = yaml.safe_load(open("configs/traits/skeleton/subtree.yaml"))
SUBTREE_LENGTH_M = yaml.safe_load(open("configs/traits/subtree.yaml"))["leaf"]["subtree_length_m"]


def sapling_cloud(seed: int, season: str = "summer", density: float = 15_000.0):
    """Surface samples of a 0.8 m synthetic broadleaf and their truth labels (0 wood, 1 leaf)."""
    s = season_variant(grow_sapling("s", SaplingSpec(height_m=0.8), np.zeros(3), np.random.default_rng(seed)), season)
    mesh = sapling_mesh(s, 1, np.random.default_rng(seed + 1))
    xyz, _, face = sample_surface(mesh, density, np.random.default_rng(seed + 2))
    return xyz, mesh.labels[face]


def test_subtree_reach_of_a_known_tree():
    stem = polyline([(0, 0, 0), (0, 0, 1.0)], 0.1)  # 11 nodes, 0.1 m apart
    side = polyline([(0, 0, 0.5), (0.3, 0, 0.5)], 0.1)[1:]  # 0.3 m branch from the stem at 0.5 m
    tree = build_tree(np.vstack([stem, side]), k=4)
    reach = subtree_reach(tree)
    assert reach[tree.root] == pytest.approx(1.0)
    junction = int(np.argmin(np.linalg.norm(tree.nodes - [0, 0, 0.5], axis=1)))
    assert reach[junction] == pytest.approx(0.5)  # the stem's remaining 0.5 m beats the 0.3 m branch
    assert np.allclose(reach[tree.tips()], 0.0)


@pytest.fixture(scope="module")
def summer():
    out = []
    for seed in (0, 1):
        xyz, labels = sapling_cloud(seed)
        sk = skeletonize(xyz, SUBTREE)
        out.append((xyz, labels, sk))
    return out


def test_subtree_rule_lwr_within_25_percent_and_beats_the_tip_rule(summer):
    for xyz, labels, sk in summer:
        truth = (labels == 1).sum() / (labels == 0).sum()
        c = (sk.contraction.points, sk.contraction.contracted)
        sub = segment_subtrees(xyz, sk.tree, c, SUBTREE_LENGTH_M)
        tip = segment_leaves(xyz, sk.tree, 0.012)
        f_sub, f_tip = wood_scores(sub.leaf, labels)["wood_f1"], wood_scores(tip.leaf, labels)["wood_f1"]
        print(f"truth LWR {truth:.2f}: subtree {sub.lwr:.2f} F1 {f_sub:.2f}; tip 1.2 cm {tip.lwr:.2f} F1 {f_tip:.2f}")
        assert abs(sub.lwr - truth) < 0.25 * truth
        assert f_sub > f_tip + 0.1
        assert tip.lwr < 0.2 * truth  # the paper's rule on leafy clouds calls nearly everything wood
