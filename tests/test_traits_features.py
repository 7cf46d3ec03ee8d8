"""Feature leaf rule: features on analytic shapes, the logistic fit against a known model, the default
config on the ``tiny`` world's truth clouds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sapling_jax.io import read_cloud
from sapling_jax.traits.classifier import fit_wood_model, model_from_config, smooth, wood_probability
from sapling_jax.traits.features import (
    axis_consistency,
    ball_moments,
    extent_features,
    feature_names,
    flow_feature_names,
    flow_features,
    neighbours,
    point_features,
    subtree_sizes,
)
from sapling_jax.traits.measure import measure_traits
from sapling_jax.traits.segmentation import wood_scores

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def column(name: str) -> int:
    return feature_names().index(name)


def test_vertical_line_is_linear_vertical_and_line_supported():
    rng = np.random.default_rng(0)
    z = np.sort(rng.uniform(0, 1, 400))
    xyz = np.stack([1e-7 * rng.normal(size=400), 1e-7 * rng.normal(size=400), z], axis=1)
    f = point_features(xyz)
    for k in (8, 16, 32):
        assert np.median(f[:, column(f"linearity@{k}")]) > 0.99
        assert np.median(f[:, column(f"axis_z@{k}")]) > 0.99
    assert np.median(f[:, column("line_support")]) >= 15 / 16  # every other neighbour lies on the line
    h = f[:, column("height")]
    assert h.min() == pytest.approx(0.0) and h.max() == pytest.approx(1.0)


def test_horizontal_plane_is_planar_with_vertical_normal():
    rng = np.random.default_rng(1)
    xyz = np.column_stack([rng.uniform(0, 1, (2000, 2)), 1e-5 * rng.normal(size=2000)])
    f = point_features(xyz)
    for k in (8, 16, 32):
        flat = f[:, column(f"linearity@{k}")] + f[:, column(f"planarity@{k}")]  # 1 − λ3/λ1
        assert np.median(flat) > 0.999
        assert np.median(f[:, column(f"sphericity@{k}")]) < 1e-3
        assert np.median(f[:, column(f"normal_z@{k}")]) > 0.999
    assert np.median(f[:, column("planarity@32")]) > np.median(f[:, column("linearity@32")])
    # a strip of width 2τ through a patch of k neighbours holds a small share of them
    assert np.median(f[:, column("line_support")]) < 0.5


def test_fit_recovers_a_known_quadratic_logistic_model():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(20_000, 2))
    p_true = 1 / (1 + np.exp(-(0.5 + 2 * x[:, 0] - x[:, 1] + 1.5 * x[:, 0] * x[:, 1] - x[:, 1] ** 2)))
    y = rng.random(len(x)) < p_true
    model = fit_wood_model(x, y, ["a", "b"], ridge=1e-3)
    test = rng.normal(size=(5000, 2))
    p_test = 1 / (1 + np.exp(-(0.5 + 2 * test[:, 0] - test[:, 1] + 1.5 * test[:, 0] * test[:, 1] - test[:, 1] ** 2)))
    assert np.mean(np.abs(wood_probability(model, test) - p_test)) < 0.02
    again = model_from_config(model.as_dict())
    assert np.allclose(wood_probability(again, test), wood_probability(model, test))
    with pytest.raises(ValueError, match="sizes disagree"):
        model_from_config({**model.as_dict(), "weights": model.weights[:-1].tolist()})


def test_smoothing_is_a_neighbourhood_mean():
    xyz = np.column_stack([np.arange(10.0), np.zeros(10), np.zeros(10)])
    v = np.zeros(10)
    v[5] = 1.0
    s = smooth(v, xyz, k=3, rounds=1)  # neighbours of 5: 4, 5, 6
    assert s[4] == pytest.approx(1 / 3) and s[5] == pytest.approx(1 / 3) and s[6] == pytest.approx(1 / 3)
    assert s[2] == 0.0 and s.sum() == pytest.approx(1.0)
    assert np.allclose(smooth(np.full(10, 0.7), xyz, k=4, rounds=3), 0.7)


@pytest.fixture(scope="module")
def default_cfg():
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CONFIGS), version_base=None):
        c = compose("traits", overrides=["cloud=x"])
    return OmegaConf.to_container(c.traits, resolve=True)


def test_default_feature_rule_on_the_tiny_truth(tiny_world, default_cfg):
    """The tiny world's sapling (0.9 m, sparse: ~2k points, voxel centroids ~8 mm apart) is unseen. Measured
    with the default mixed_flow_extent_winter_path model: summer F1 0.64, LWR +5 % (mixed_flow_extent_winter:
    0.63, +4 %, its expected leaf count; with the
    fixed threshold of mixed_flow_extent.yaml 0.57, +107 %: so sparse a cloud breaks the flow graph into ~200
    pieces and P(wood) of its twigs drops under the fixed threshold; subtree rule F1 0.37); winter: leaf-off.
    The F1 floor sits below so a regression to the subtree or tip-radius rule's wood F1 fails."""
    assert default_cfg["leaf"]["rule"] == "features"
    gt = tiny_world / "ground_truth" / "saplings"
    seen = set()
    for season_dir in sorted(gt.glob("*/*")):
        if not (season_dir / "cloud.ply").exists():
            continue
        cloud = read_cloud(season_dir / "cloud.ply")
        truth = json.loads((season_dir / "traits.json").read_text())
        t = measure_traits(cloud, default_cfg)
        scores = wood_scores(t.leaf_wood.leaf, cloud.labels)
        seen.add(season_dir.name)
        if truth["n_leaf"] == 0:
            assert t.leaf_wood.lwr < 0.05 and "leaf-off" in t.leaf_wood.radius_method
            assert scores["wood_recall"] > 0.95
        else:
            assert t.leaf_wood.rule == "features"
            assert scores["wood_f1"] > 0.5, scores
            assert abs(t.leaf_wood.lwr - truth["lwr"]) / truth["lwr"] < 0.25
            assert 0.0 < np.mean(t.leaf_wood.score[cloud.labels == 1]) < np.mean(t.leaf_wood.score[cloud.labels == 0])
    assert {"summer", "winter"} <= seen


def test_extent_features_of_a_grid_line_a_grid_plane_and_a_bent_line():
    """Voxel-like grids (spacing s = 5 mm) in a 2 cm ball: a line holds 2r/s + 1 points spread
    uniformly along e1 (var = s² Σk²/(2K+1)), a plane ~π r²/s²; the principal axis of a straight line is
    the same at 2 and 4 cm, that of a right-angled corner is not."""
    s, r = 0.005, 0.02
    k = np.arange(-40, 41)
    line = np.column_stack([k * s, np.zeros_like(k), np.zeros_like(k)]).astype(np.float64)
    i, j = np.meshgrid(k, k)
    plane = np.column_stack([i.ravel() * s, j.ravel() * s, np.zeros(i.size)])
    for xyz, centre in ((line, 40), (plane, len(plane) // 2)):
        d, nbr = neighbours(xyz, 120)
        n, ev, _, _ = ball_moments(xyz, d, nbr, r + 1e-9)
        f = extent_features(n, ev, r, s)[centre]
        if xyz is line:
            kk = np.arange(-4, 5)
            assert n[centre] == 9
            assert f[0] == pytest.approx(np.log(9 / 4))
            assert f[1] == pytest.approx(np.sqrt(s * s * np.mean(kk**2)) / r)
            assert f[2] < 1e-6
        else:
            assert n[centre] == np.sum(i**2 + j**2 <= 16)  # 49 grid points in the disc of radius 4 s
            assert f[0] == pytest.approx(np.log(49 / 4))
            assert f[2] < 1e-6  # flat: λ3 = 0
    straight = neighbours(line, 120)
    e = [ball_moments(line, *straight, rad)[2][:, :, 2] for rad in (0.02, 0.04)]
    assert np.allclose(axis_consistency(*e)[30:50], 1.0)
    corner = np.vstack([line[line[:, 0] <= 0], line[line[:, 0] > 0][:, [1, 0, 2]]])  # x-arm then y-arm
    near = neighbours(corner, 120)
    e = [ball_moments(corner, *near, rad)[2][:, :, 2] for rad in (0.01, 0.06)]
    at = np.flatnonzero(np.abs(corner[:, 0] + 0.01) < 1e-9)  # 1 cm along the x-arm from the corner
    assert axis_consistency(*e)[at][0] < 0.9  # 1 cm ball: along x; 6 cm ball: the L's diagonal


def test_subtree_sizes_of_a_known_forest():
    #        0           6
    #      1   2         7
    #    3   4
    #    5
    pred = np.array([-1, 0, 0, 1, 1, 3, -1, 6])
    assert subtree_sizes(pred).tolist() == [6, 4, 1, 2, 1, 1, 2, 1]
    chain = np.arange(-1, 999)  # a 1000-node path: node i carries the 1000 − i nodes from it to the end
    assert np.array_equal(subtree_sizes(chain), 1000 - np.arange(1000))


def test_flow_features_of_a_stem_with_leaves_and_a_u_bend():
    """A 5 mm grid stem of n points: point i carries the n − i points above it (and the leaves above), so
    ``max log2 S`` over its 8 nearest (i − 4 … i + 4) lies in [log2(n − i), log2(n − i + 4 + leaves)]; a
    leaf patch hanging off it carries only itself. An arch (up h, across L, down to ``low``) has at its far
    end the path ratio (2 h + L − low) / √(L² + low²); a straight stem 1."""
    s, n = 0.005, 200
    stem = np.column_stack([np.zeros(n), np.zeros(n), s * np.arange(n)])
    i, j = np.meshgrid(np.arange(1, 7), np.arange(-3, 4))
    leaves = [np.column_stack([s * i.ravel() + 0.004, s * j.ravel(), np.full(i.size, z)]) for z in (0.2, 0.5, 0.8)]
    xyz = np.vstack([stem, *leaves])
    d, nbr = neighbours(xyz, 64)
    f = flow_features(xyz, d, nbr, 4 * s)
    col = {name: k for k, name in enumerate(flow_feature_names())}
    inner = np.arange(10, 150)
    fm = f[inner, col["flow_max@8"]]
    assert np.all(fm >= np.log2(n - inner) - 1e-9)
    assert np.all(fm <= np.log2(n - inner + 4 + 3 * i.size) + 1e-9)  # + the leaves above it
    assert np.allclose(f[10:n, col["geodesic_ratio"]], 1.0, atol=1e-6)
    far = np.concatenate([np.flatnonzero((xyz[:, 0] > 0.025) & (np.abs(xyz[:, 2] - z) < 1e-9)) for z in (0.2, 0.5)])
    assert np.all(f[far, col["flow_max@8"]] <= np.log2(i.size)) and np.all(f[10:150, col["flow_max@8"]] > 5)
    h, gap, low = 0.3, 0.1, 0.05  # an arch: up the first arm, across, down the second to ``low``
    up = s * np.arange(int(h / s) + 1)
    across = s * np.arange(1, int(gap / s))
    down = up[up >= low]
    u = np.vstack([np.column_stack([np.zeros_like(up), np.zeros_like(up), up]),
                   np.column_stack([across, np.zeros_like(across), np.full_like(across, up[-1])]),
                   np.column_stack([np.full_like(down, gap), np.zeros_like(down), down])])
    fu = flow_features(u, *neighbours(u, 32), 4 * s)
    end = len(u) - len(down)  # the second arm's lowest point
    path = up[-1] + gap + (up[-1] - low)
    assert fu[end, col["geodesic_ratio"]] == pytest.approx(path / np.hypot(gap, low), rel=0.01)
    apart = np.vstack([stem, stem + [0.5, 0.0, 0.1]])  # two components: each grows from its own lowest point
    fa = flow_features(apart, *neighbours(apart, 16), 4 * s)
    for part in (fa[:n], fa[n:]):
        assert np.all((part[inner, 0] >= np.log2(n - inner) - 1e-9) & (part[inner, 0] <= np.log2(n - inner + 4) + 1e-9))
