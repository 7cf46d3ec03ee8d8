"""Topology graph structure against analytic trees: a Y fork, a fork into two parallel prongs 1 cm apart, and
needle-spur removal (``prune_spurs``) on hand-made trees with known leaf shares."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from sapling_jax.traits.bifurcations import bifurcation_points, count_bifurcations
from sapling_jax.traits.measure import skeletonize
from sapling_jax.traits.topology import TreeGraph, build_tree, node_share, prune, prune_spurs

ACCURATE = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/traits/skeleton/accurate.yaml").read_text())


def polyline(a, b, step: float) -> np.ndarray:
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
    return a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a)


def tube(a, b, radius: float, spacing: float, rng) -> np.ndarray:
    """Uniform samples of the side of the cylinder of ``radius`` around the segment a→b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = b - a
    length = np.linalg.norm(axis)
    axis /= length
    u = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    n = int(2 * np.pi * radius * length / spacing**2)
    t, phi = rng.random(n) * length, rng.random(n) * 2 * np.pi
    return a + t[:, None] * axis + radius * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)


def tuning_fork(gap: float = 0.01, radius: float = 0.01):
    """Stem (0, 0, 0)→(0, 0, 0.3), arms out to x = ±(radius + gap/2), then two parallel vertical prongs to
    z = 0.7: their surfaces ``gap`` apart. Axis segments; the fork at (0, 0, 0.3)."""
    h = radius + gap / 2
    return [((0, 0, 0), (0, 0, 0.3)), ((0, 0, 0.3), (-h, 0, 0.34)), ((-h, 0, 0.34), (-h, 0, 0.7)),
            ((0, 0, 0.3), (h, 0, 0.34)), ((h, 0, 0.34), (h, 0, 0.7))]


def test_a_y_fork_of_axis_nodes_is_one_junction_at_the_fork_with_two_tips():
    step = 0.012
    fork = np.array([0.0, 0.0, 0.3])
    nodes = np.concatenate([polyline((0, 0, 0), fork, step), polyline(fork, (0.2, 0, 0.55), step),
                            polyline(fork, (-0.2, 0, 0.55), step), [[0.0, 0.0, 0.0]]])
    tree = build_tree(nodes, 15)
    b = count_bifurcations(tree)
    assert (b.deg3, b.sum, b.tips) == (1, 1, 2)
    assert np.linalg.norm(bifurcation_points(tree)[0] - fork) < step


def test_parallel_prongs_1cm_apart_are_not_bridged_by_the_node_tree():
    """Axis nodes (12 mm apart, the accurate node grid) of two prongs whose 1 cm thick surfaces are 1 cm apart."""
    nodes = np.concatenate([polyline(a, b, 0.012) for a, b in tuning_fork(gap=0.01)] + [[[0.0, 0.0, 0.0]]])
    tree = build_tree(nodes, 15)
    b = count_bifurcations(tree)
    assert (b.deg3, b.tips) == (1, 2)  # a rung between the prongs would add two junctions
    e = tree.edges
    high = nodes[:, 2] > 0.35
    assert not np.any(high[e[:, 0]] & high[e[:, 1]] & (np.sign(nodes[e[:, 0], 0]) != np.sign(nodes[e[:, 1], 0])))


def test_the_accurate_skeleton_resolves_parallel_prongs_4cm_apart():
    """Through the contraction: prongs 4 cm apart stay two (their contracted points 3.0 cm off the midline, the
    axes at 3.0 cm). At 1 and 2 cm the contraction itself pulls both prongs onto the midline (median 0.1 and
    0.3 cm off it, measured): one node chain, no topology rule can split it again."""
    rng = np.random.default_rng(0)
    xyz = np.concatenate([tube(a, b, 0.01, 0.003, rng) for a, b in tuning_fork(gap=0.04)])
    sk = skeletonize(xyz - xyz.mean(axis=0), ACCURATE, height_m=0.7)
    assert (sk.bifurcations.deg3, sk.bifurcations.tips) == (1, 2), sk.bifurcations
    nodes = sk.tree.nodes + xyz.mean(axis=0)
    high = nodes[:, 2] > 0.4
    e = sk.tree.edges
    assert not np.any(high[e[:, 0]] & high[e[:, 1]] & (np.sign(nodes[e[:, 0], 0]) != np.sign(nodes[e[:, 1], 0])))
    assert np.linalg.norm(bifurcation_points(sk.tree, sk.join_m)[0] + xyz.mean(axis=0) - [0, 0, 0.3]) < 0.05


def hand_tree() -> TreeGraph:
    """Stem 0–7 (z up, 2 cm steps, 14 cm); a branch 8-9-10 off node 2 (+x, 6.5 cm); a spur 11-12 off node 3
    (−x, 4 cm)."""
    stem = [[0, 0, 0.02 * i] for i in range(8)]
    nodes = np.array(stem + [[.02, 0, .05], [.04, 0, .06], [.06, 0, .07], [-.02, 0, .06], [-.04, 0, .06]], float)
    parent = np.array([-1, 0, 1, 2, 3, 4, 5, 6, 2, 8, 9, 3, 11])
    return TreeGraph(nodes, parent, 0)


def test_prune_spurs_removes_leaf_only_twigs_at_any_length_and_keeps_branches_with_wood():
    tree = hand_tree()
    assert count_bifurcations(tree).deg3 == 2
    share = np.zeros(13)
    share[[11, 12]] = 1.0  # the spur stands for needles only
    share[[9, 10]] = 1.0  # the branch's outer nodes too, but node 8 stands for its wood
    out = prune_spurs(tree, share, 0.9)
    assert len(out.nodes) == 11 and count_bifurcations(out).deg3 == 1
    kept = {tuple(p) for p in out.nodes}
    assert tuple(tree.nodes[12]) not in kept and tuple(tree.nodes[10]) in kept
    share[8] = 0.95  # now the branch is leaf-only too: both side twigs go, the stem stays whole
    out = prune_spurs(tree, share, 0.9)
    assert count_bifurcations(out).deg3 == 0 and len(out.nodes) == 8
    assert len(prune_spurs(tree, share, 0.9, max_length=0.05).nodes) == 11  # only the 4 cm spur is short enough
    # where every child of a junction is leaf-only, the longest stays (no branch is shortened)
    share[:] = 1.0
    out = prune_spurs(tree, share, 0.9)
    assert len(out.nodes) == 8 and np.allclose(out.nodes[:, 0], 0.0)


def test_prune_still_removes_short_twigs_only():
    tree = hand_tree()
    out = prune(tree, 0.045)  # the spur is 4 cm, the branch 6.5 cm long
    assert len(out.nodes) == 11 and count_bifurcations(out).deg3 == 1
    assert tuple(tree.nodes[12]) not in {tuple(p) for p in out.nodes}
    assert len(prune(tree, 0.0).nodes) == 13


def test_node_share_is_the_flagged_fraction_of_the_points_nearest_each_node():
    nodes = np.array([[0.0, 0, 0], [1.0, 0, 0], [5.0, 0, 0]])
    contracted = np.array([[0.1, 0, 0], [-0.1, 0, 0], [0.2, 0, 0], [0.9, 0, 0], [1.2, 0, 0]])
    flag = np.array([True, False, False, True, True])
    assert np.allclose(node_share(nodes, contracted, flag), [1 / 3, 1.0, 0.0])
