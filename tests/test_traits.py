"""Traits on analytic clouds with known answers (cylinders, branching trees, leaf discs) and real trees."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import real_path
from scipy.stats import gaussian_kde

from sapling_jax.io import Cloud, InputError, read_cloud
from sapling_jax.traits.bifurcations import count_bifurcations, pruning_curve
from sapling_jax.traits.height import stem_height
from sapling_jax.traits.measure import measure_traits, skeletonize
from sapling_jax.traits.profile import kde_reflected, vertical_profile
from sapling_jax.traits.segmentation import wood_scores
from sapling_jax.traits.topology import TreeGraph, build_tree, collapse, prune

# stem (0,0,0)→(0,0,0.9); laterals at 0.3 and 0.55; fork of the stem top at 0.9: 3 branch points of degree 3
TREE = [((0, 0, 0), (0, 0, 0.9), 0.012),
        ((0, 0, 0.3), (0.28, 0.0, 0.5), 0.006),
        ((0, 0, 0.55), (-0.1, 0.27, 0.75), 0.006),
        ((0, 0, 0.9), (0.15, 0.05, 1.15), 0.007),
        ((0, 0, 0.9), (-0.14, -0.06, 1.12), 0.007)]
TREE_BIFURCATIONS = 3
TREE_TOP = 1.15


def cylinder(a, b, r, spacing, rng) -> np.ndarray:
    """Surface samples of the open cylinder of radius ``r`` around segment a→b (about ``spacing`` apart)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = b - a
    length = np.linalg.norm(axis)
    d = axis / length
    u = np.cross(d, [1.0, 0, 0] if abs(d[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    n = max(int(2 * np.pi * r * length / spacing**2), 20)
    t, s = rng.uniform(0, 2 * np.pi, n), rng.uniform(0, length, n)
    return a + s[:, None] * d + r * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)


def analytic_tree(spacing=0.004, leaves=False, seed=0, tree=TREE) -> Cloud:
    """Wood cylinders (label 0) and, with ``leaves``, a leaf disc (label 1) of radius 3 cm on each tip."""
    rng = np.random.default_rng(seed)
    parts, labels = [], []
    for a, b, r in tree:
        parts.append(cylinder(a, b, r, spacing, rng))
        labels.append(np.zeros(len(parts[-1]), np.int32))
    if leaves:
        for a, b, _ in tree[1:]:
            a, b = np.asarray(a, float), np.asarray(b, float)
            d = (b - a) / np.linalg.norm(b - a)
            centre = b + 0.035 * d
            u = np.cross(d, [0, 0, 1.0])
            u /= np.linalg.norm(u)
            n = int(np.pi * 0.03**2 / (0.6 * spacing) ** 2)
            rr, t = 0.03 * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n)
            parts.append(centre + rr[:, None] * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * d))
            labels.append(np.ones(n, np.int32))
    return Cloud(np.vstack(parts), labels=np.concatenate(labels))


# ---------------------------------------------------------------- height


def test_height_ignores_isolated_outliers_and_uses_given_ground():
    rng = np.random.default_rng(1)
    xyz = cylinder((0, 0, 0), (0, 0, 1.0), 0.01, 0.003, rng)
    floaters = rng.uniform([-0.5, -0.5, 1.2], [0.5, 0.5, 1.6], (6, 3))  # NeRF floaters above the top
    h = stem_height(np.vstack([xyz, floaters]))
    assert abs(h.height_m - 1.0) < 0.005  # uniform samples: max z within ~1/N of the true top
    assert not h.inliers[-6:].any()
    assert abs(stem_height(xyz, ground_z=-0.25).height_m - 1.25) < 0.005
    assert "given ground" in stem_height(xyz, ground_z=0.0).method
    assert "lowest point" in h.method  # a stem alone holds no ground: its base is the ground


def test_height_of_a_column_on_a_slope_is_taken_above_its_own_ground_at_the_stem():
    """A TLS-like column: a 1 m stem 12 cm off the column's centre on a 0.15 slope with ground all around it (3 mm
    noise). The lowest point lies 12 cm downhill of the stem's ground; the cloud's own ground at the stem gives the
    height within 5 mm. Cut to the stem alone, the same cloud is measured above its base."""
    rng = np.random.default_rng(3)

    def terrain(xy):
        return 0.15 * xy[:, 0] + 0.05 * xy[:, 1]

    stem_xy = np.array([0.12, -0.05])
    xy = rng.uniform(-0.8, 0.8, (8000, 2))
    ground = np.c_[xy, terrain(xy) + rng.normal(0, 0.003, len(xy))]
    z0 = terrain(stem_xy[None])[0]
    stem = cylinder((*stem_xy, z0), (*stem_xy, z0 + 1.0), 0.01, 0.003, rng)
    h = stem_height(np.vstack([ground, stem]))
    assert "own ground" in h.method and abs(h.height_m - 1.0) < 0.005
    assert np.vstack([ground, stem])[:, 2].min() < z0 - 0.1  # what the height was measured from before
    assert "lowest point" in stem_height(stem).method


# ---------------------------------------------------------------- topology and bifurcations


def polyline(points, step=0.01) -> np.ndarray:
    out = []
    for a, b in zip(points[:-1], points[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(int(np.linalg.norm(b - a) / step), 1)
        out.append(a + np.linspace(0, 1, n, endpoint=False)[:, None] * (b - a))
    out.append(np.asarray(points[-1], float)[None])
    return np.vstack(out)


def test_tree_on_known_graph_degrees_lengths_orders_and_pruning():
    stem = polyline([(0, 0, 0), (0, 0, 1.0)])
    side = polyline([(0, 0, 0.5), (0.3, 0, 0.7)])[1:]  # 0.36 m branch from the stem at 0.5 m
    twig = polyline([(0, 0, 0.8), (0.0, 0.02, 0.81)], 0.005)[1:]  # a 2.2 cm twig
    tree = build_tree(np.vstack([stem, side, twig]))
    assert tree.nodes[tree.root, 2] == 0.0
    b = count_bifurcations(tree)
    assert (b.deg3, b.sum, b.tips) == (2, 2, 3)
    topo = collapse(tree)
    assert len(topo.edges) == 5
    assert np.isclose(topo.length.sum(), 1.0 + np.hypot(0.3, 0.2) + np.hypot(0.02, 0.01), atol=0.02)
    stem_len = topo.length[topo.branch_order == 0].sum()
    assert np.isclose(stem_len, 1.0, atol=0.02)
    assert set(topo.branch_order.tolist()) == {0, 1}
    pruned = prune(tree, 0.05)
    assert count_bifurcations(pruned).deg3 == 1
    curve = pruning_curve(tree, [0.0, 0.05, 0.5])
    assert curve.deg3.tolist() == [2, 1, 0]  # 0.5 m removes the side branch but never the stem


def test_forest_is_joined_into_one_tree_rooted_at_the_base():
    lower = polyline([(0, 0, 0), (0, 0, 0.4)])
    upper = polyline([(0, 0, 0.6), (0, 0, 1.0)])  # a 20 cm gap: the kNN graph has two components
    tree = build_tree(np.vstack([upper, lower]), k=3)
    assert (tree.parent < 0).sum() == 1
    assert tree.nodes[tree.root, 2] == 0.0
    assert count_bifurcations(tree).deg3 == 0  # joined end to end: still a path


def test_skeleton_bifurcations_of_analytic_tree_accurate_point():
    cloud = analytic_tree()
    sk = skeletonize(cloud.xyz, {"down_sample": 0.008, "prune_length_m": 0.03})
    assert sk.bifurcations.deg3 == TREE_BIFURCATIONS
    assert sk.bifurcations.sum == TREE_BIFURCATIONS
    # skeleton nodes lie on the axes: within the largest radius plus a voxel of the true segments
    tree_nodes = sk.tree.nodes
    d = np.min([_segment_distance(tree_nodes, a, b) for a, b, _ in TREE], axis=0)
    assert np.median(d) < 0.01


def _segment_distance(p, a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)


def test_measure_traits_analytic_leafy_tree():
    cloud = analytic_tree(leaves=True)
    cfg = {"accurate": {"down_sample": 0.008, "prune_length_m": 0.03},
           "segmentation": {"down_sample": 0.004}, "leaf": {"radius_m": 0.05}}
    t = measure_traits(cloud, cfg)
    true_top = max(cloud.xyz[:, 2])
    assert abs(t.height.height_m - (true_top - cloud.xyz[:, 2].min())) < 0.02
    s = wood_scores(t.leaf_wood.leaf, cloud.labels)
    assert s["wood_f1"] > 0.8
    true_lwr = (cloud.labels == 1).sum() / (cloud.labels == 0).sum()
    assert abs(t.leaf_wood.lwr - true_lwr) < 0.5 * true_lwr
    summary = t.summary()
    for key in ("height_m", "height_method", "bifurcations_deg3", "bifurcations_sum", "n_leaf", "n_wood",
                "lwr", "leaf_radius_m", "n_points", "profile"):
        assert key in summary
    assert summary["wood_scores"]["wood_f1"] == s["wood_f1"]


# ---------------------------------------------------------------- profile


def test_reflected_kde_matches_scipy_gaussian_kde_with_mirrored_samples():
    rng = np.random.default_rng(2)
    h = np.concatenate([rng.uniform(0, 0.2, 300), rng.normal(0.7, 0.1, 700).clip(0, 1)])
    z = np.linspace(0, 1.0, 101)
    b = 0.04
    ours = kde_reflected(h, z, b, 1.0)
    ref = gaussian_kde(h, bw_method=b / h.std(ddof=1))
    expected = ref(z) + ref(-z) + ref(2.0 - z)
    np.testing.assert_allclose(ours, expected, rtol=2e-3, atol=1e-3)
    assert abs(np.trapezoid(ours, z) - 1.0) < 0.01


def test_voxel_occupancy_profile_counts_layers():
    xyz = np.array([[0.0, 0, 0.01], [0.05, 0, 0.01], [0.005, 0, 0.012], [0, 0, 0.5]])
    p = vertical_profile(xyz, 0.0, 0.6, bandwidth_m=0.05, voxel_m=0.02)
    assert p.occupied_m3[0] == pytest.approx(2 * 0.02**3)  # two occupied voxels in the first layer
    assert p.occupied_m3[25] == pytest.approx(0.02**3)
    assert p.occupied_m3.sum() == pytest.approx(3 * 0.02**3)


# ---------------------------------------------------------------- bad inputs


def test_bad_inputs_empty_nan_plane_collinear():
    with pytest.raises(InputError, match="empty"):
        measure_traits(Cloud(np.zeros((0, 3))))
    rng = np.random.default_rng(3)
    plane = np.c_[rng.uniform(0, 1, (500, 2)), np.full(500, 3.0)]
    with pytest.raises(InputError, match="horizontal plane"):
        measure_traits(Cloud(plane))
    line = np.outer(rng.uniform(0, 1, 200), [0.1, 0.2, 1.0])
    with pytest.raises(InputError, match="collinear"):
        measure_traits(Cloud(line))
    with pytest.raises(InputError, match="finite"):
        measure_traits(Cloud(np.full((100, 3), np.nan)))


def test_nan_points_dropped_and_utm_offset_gives_same_traits():
    cloud = analytic_tree(spacing=0.006)
    cfg = {"accurate": {"prune_length_m": 0.03}, "segmentation": {"down_sample": 0.012}}
    local = measure_traits(cloud, cfg)
    utm = np.array([612_345.0, 5_734_567.0, 123.0])
    xyz = np.vstack([cloud.xyz + utm, np.full((7, 3), np.nan)])
    far = measure_traits(Cloud(xyz), cfg)
    assert far.n_dropped_nonfinite == 7 and far.n_points == len(cloud)
    assert far.height.height_m == pytest.approx(local.height.height_m, abs=1e-6)
    assert far.accurate.bifurcations.deg3 == local.accurate.bifurcations.deg3 == TREE_BIFURCATIONS
    assert far.summary()["top_z"] == pytest.approx(TREE_TOP + utm[2], abs=0.01)


def test_vertical_plane_tree_is_measured():
    """A 'drawn' tree (all points in the x-z plane) is coplanar but has a skeleton: a Y."""
    rng = np.random.default_rng(4)
    y_shape = [((0, 0, 0), (0, 0, 0.5)), ((0, 0, 0.5), (0.3, 0, 0.9)), ((0, 0, 0.5), (-0.3, 0, 0.9))]
    strips = []
    for a, b in y_shape:
        a, b = np.asarray(a, float), np.asarray(b, float)
        s, w = rng.uniform(0, 1, 1500), rng.uniform(-0.015, 0.015, 1500)
        normal = np.cross(b - a, [0, 1.0, 0])
        normal /= np.linalg.norm(normal)
        strips.append(a + s[:, None] * (b - a) + w[:, None] * normal)
    sk = skeletonize(np.vstack(strips), {"down_sample": 0.008, "prune_length_m": 0.05})
    assert sk.bifurcations.deg3 == 1


# ---------------------------------------------------------------- real trees


@pytest.mark.real
def test_real_tree_skeleton_and_height():
    cloud = read_cloud(real_path("trees", "adtree_tree1.xyz"))
    h = stem_height(cloud.xyz)
    assert h.height_m == pytest.approx(np.ptp(cloud.xyz[:, 2]), abs=1e-9)  # segmented tree: no outliers
    sk = skeletonize(cloud.xyz, {"down_sample": 0.05, "prune_length_m": 0.1})
    tree = sk.tree
    assert isinstance(tree, TreeGraph) and (tree.parent < 0).sum() == 1
    assert tree.nodes[tree.root, 2] < cloud.xyz[:, 2].min() + 0.2  # rooted at the stem base
    assert 10 <= sk.bifurcations.deg3 <= 200
