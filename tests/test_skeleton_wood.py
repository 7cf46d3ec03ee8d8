"""Wood-aware contraction (``wood_contraction``): a Y-branch with a ball of leaves beside its fork.

With every point in the Laplacian the wood rows are pulled toward the leaf ball: the junction leaves the stem
axis for the ball and the leaves' contracted envelope adds false junctions (measured 2-3 groups, 2.0-3.2 cm from
the fork, 0.9-3.9 cm off the axis). Contracting the wood points alone gives the one true fork on the stem axis.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from test_traits import cylinder

from sapling_jax.traits.bifurcations import bifurcation_points
from sapling_jax.traits.measure import contraction_points, skeletonize

ACCURATE = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/traits/skeleton/accurate.yaml").read_text())
FORK = np.array([0.0, 0.0, 0.4])
Y_BRANCH = [((0, 0, 0), (0, 0, 0.4), 0.01), ((0, 0, 0.4), (0.2, 0, 0.7), 0.006), ((0, 0, 0.4), (-0.2, 0, 0.7), 0.006)]
HEIGHT = 0.7


def leafy_fork(offset, n_leaves=80, seed=0) -> tuple[np.ndarray, np.ndarray]:
    """Surface samples of ``Y_BRANCH`` (4 mm apart) and ``n_leaves`` 1.5 cm leaf discs scattered (σ 3 cm) around
    ``FORK + offset``; returns the points and their leaf mask."""
    rng = np.random.default_rng(seed)
    wood = np.vstack([cylinder(a, b, r, 0.004, rng) for a, b, r in Y_BRANCH])
    leaves = []
    for _ in range(n_leaves):
        centre = FORK + np.asarray(offset) + 0.03 * rng.normal(size=3)
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        u = np.cross(normal, [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(normal, u)
        r, t = 0.015 * np.sqrt(rng.uniform(0, 1, 60)), rng.uniform(0, 2 * np.pi, 60)
        leaves.append(centre + r[:, None] * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v))
    leaves = np.vstack(leaves)
    return np.vstack([wood, leaves]), np.r_[np.zeros(len(wood), bool), np.ones(len(leaves), bool)]


@pytest.mark.parametrize("offset", [(0.05, 0.0, 0.02), (0.04, 0.03, 0.03)])
def test_wood_contraction_puts_the_one_junction_on_the_fork_where_the_leaf_ball_pulled_it_off(offset):
    xyz, leaf = leafy_fork(offset)
    assert leaf.mean() >= ACCURATE["wood_leaf_share"]  # a leafy cloud: the option applies
    wood = skeletonize(xyz, {**ACCURATE, "wood_contraction": True}, height_m=HEIGHT, leaf=leaf)
    assert wood.bifurcations.deg3 == 1
    junction = bifurcation_points(wood.tree, wood.join_m)[0]
    # the surfaces of stem and branches meet above the axis point: on the axis, within 2.5 cm above the fork
    assert np.linalg.norm(junction[:2] - FORK[:2]) < 0.005 and 0 <= junction[2] - FORK[2] < 0.025
    assert len(wood.contraction.points) < 0.6 * len(skeletonize(xyz, {**ACCURATE, "wood_contraction": False},
                                                                   height_m=HEIGHT).contraction.points)
    plain = skeletonize(xyz, {**ACCURATE, "wood_contraction": False}, height_m=HEIGHT, leaf=leaf)
    off_axis = np.linalg.norm(bifurcation_points(plain.tree, plain.join_m)[:, :2] - FORK[:2], axis=1)
    assert plain.bifurcations.deg3 > 1 and off_axis.max() > 0.01  # the leaf envelope's junctions


def test_contraction_points_keep_every_point_of_a_bare_or_needled_cloud_or_without_a_mask():
    xyz = np.random.default_rng(0).normal(size=(100, 3))
    leaf = np.arange(100) < 30  # a conifer's share of needles: below wood_leaf_share
    cfg = {**ACCURATE, "wood_contraction": True}
    points, wood_only = contraction_points(xyz, cfg, lambda: leaf)
    assert points is xyz and not wood_only
    points, wood_only = contraction_points(xyz, cfg, lambda: np.arange(100) < 80)
    assert wood_only and np.array_equal(points, xyz[80:])
    assert contraction_points(xyz, cfg, lambda: None)[1] is False
    assert contraction_points(xyz, cfg, lambda: np.ones(100, bool))[1] is False  # all leaf: nothing to contract
    assert contraction_points(xyz, {**cfg, "wood_contraction": False}, lambda: np.arange(100) < 80)[1] is False


def test_a_leaf_function_without_a_model_leaves_the_skeleton_as_without_a_mask():
    from test_skeleton import wire_tree
    from test_traits import TREE_BIFURCATIONS, TREE_TOP

    xyz = wire_tree()  # a cloud of curves: the spur rule asks for the mask too
    cfg = {**ACCURATE, "wood_contraction": True}
    assert skeletonize(xyz, cfg, height_m=TREE_TOP, leaf=lambda: None).bifurcations.deg3 == TREE_BIFURCATIONS
