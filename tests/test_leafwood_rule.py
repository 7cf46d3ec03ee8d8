"""Source-invariant leaf/wood rule (``traits.leafwood``): voxels, ground plane, metric-ball features and the MLP
against analytic answers; the expected-leaf-count threshold against drawn labels; the previous default model
(``configs/traits/wood/mixed_flow_extent_winter.yaml``: ball, extent and flow features, fitted on leafy and bare
clouds, the threshold per cloud from the expected leaf count; the default ``mixed_flow_extent_winter_path.yaml`` adds
the path context and gap closing, tests/test_leafwood_gaps.py) against the truth labels of synthetic saplings
outside its fit set: sampled at two densities, standing on a ground plane, taller, smaller and leafier, a conifer,
leaf-off in winter."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sapling_jax.synth.mesh import sample_surface
from sapling_jax.synth.sapling import SaplingSpec, grow_sapling, sapling_mesh, season_variant
from sapling_jax.traits.classifier import fit_mlp, mlp_probability, stage_from_config
from sapling_jax.traits.features import ball_feature_names, ball_features, neighbours
from sapling_jax.traits.leafwood import (
    expected_leaf_threshold,
    feature_names,
    ground_mask,
    leaf_threshold,
    voxel_centroids,
    voxel_model_from_config,
    voxel_wood_probabilities,
    voxel_wood_probability,
)
from sapling_jax.traits.segmentation import wood_scores

MODEL = Path(__file__).resolve().parents[1] / "configs" / "traits" / "wood" / "mixed_flow_extent_winter.yaml"


def column(name: str) -> int:
    return ball_feature_names([0.08]).index(f"{name}@8cm")


def test_voxel_centroids_are_the_means_of_their_points():
    rng = np.random.default_rng(0)
    cell = np.vstack([np.zeros((1, 3), int), rng.integers(0, 4, (500, 3))])
    xyz = (cell + rng.uniform(0.01, 0.99, (501, 3))) * 0.01  # points strictly inside 1 cm voxels
    xyz[0] = 0.0  # the grid starts at the cloud's minimum
    c, inverse = voxel_centroids(xyz, 0.01)
    assert len(c) == len(np.unique(cell, axis=0))
    for v in range(len(c)):
        assert np.allclose(c[v], xyz[inverse == v].mean(axis=0))
        assert len(np.unique(cell[inverse == v], axis=0)) == 1


def test_ground_plane_is_found_under_a_stem_and_absent_without_ground():
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.8, 0.8, (20_000, 2))
    plane = np.column_stack([xy, 0.05 * xy[:, 0] - 0.03 * xy[:, 1] + rng.normal(0, 0.003, len(xy))])  # tilted
    t = rng.uniform(0, 2 * np.pi, 3000)
    stem = np.column_stack([0.01 * np.cos(t), 0.01 * np.sin(t), rng.uniform(0, 0.8, 3000)])
    g = ground_mask(np.vstack([plane, stem]))
    assert g[:len(plane)].mean() > 0.99
    assert g[len(plane):].mean() < 0.03  # the stem's first 2 cm
    assert not ground_mask(stem).any()  # a stem alone: its cells' lowest points are no plane


def test_ball_features_of_a_line_and_a_plane_do_not_depend_on_density():
    rng = np.random.default_rng(2)
    for n in (2000, 8000):  # 4x the density
        line = np.column_stack([rng.uniform(0, 1, n // 4), np.zeros(n // 4), np.zeros(n // 4)])
        plane = np.column_stack([rng.uniform(0, 1, (n, 2)), np.zeros(n)])
        for xyz, dim in ((line, 1.0), (plane, 2.0)):
            inner = np.all(np.abs(xyz[:, :2] - 0.5) < 0.3, axis=1) if dim == 2 else np.abs(xyz[:, 0] - 0.5) < 0.3
            f = ball_features(xyz, *neighbours(xyz, 400), 0.08)[inner]
            assert np.median(f[:, column("dimension")]) == pytest.approx(dim, abs=0.15)
            if dim == 1:
                assert np.median(f[:, column("linearity")]) > 0.99
            else:
                assert np.median(f[:, column("sphericity")]) < 1e-6  # λ3 = 0: flat
                assert np.median(f[:, column("planarity")]) > np.median(f[:, column("linearity")])
                assert np.median(f[:, column("normal_z")]) > 0.999


def test_mlp_recovers_a_circular_boundary_and_round_trips():
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, (20_000, 2))
    y = np.hypot(x[:, 0], x[:, 1]) < 0.6  # no linear or quadratic-free boundary
    model = fit_mlp(x, y, ["a", "b"], steps=1500, hidden=(32, 32))
    test = rng.uniform(-1, 1, (5000, 2))
    truth = np.hypot(test[:, 0], test[:, 1]) < 0.6
    assert np.mean((mlp_probability(model, test) > 0.5) == truth) > 0.97
    again = stage_from_config(model.as_dict())
    assert np.allclose(mlp_probability(again, test), mlp_probability(model, test), atol=1e-6)
    bad = model.as_dict()
    bad["layers"] = bad["layers"][1:]
    with pytest.raises(ValueError, match="sizes disagree"):
        stage_from_config(bad)


def test_expected_leaf_threshold_counts_the_leaves_a_calibrated_probability_expects():
    """Labels drawn as ``y_n ~ Bernoulli(1 − P_n)`` (leaf): the rule's leaf count is ``Σ (1 − P_n)`` up to one
    point, and that is the drawn leaf count within 4σ (σ² = Σ P(1 − P)); the smoothed ranking only decides
    which points; a cloud expecting no leaf gets none; NaN (ground) entries are left out."""
    rng = np.random.default_rng(11)
    for a, b in ((0.5, 0.5), (8.0, 2.0), (1.0, 6.0)):  # balanced, mostly wood (a conifer), mostly leaf
        p = rng.beta(a, b, 20_000)
        leaf_truth = rng.random(len(p)) < 1 - p
        smoothed = np.clip(p + rng.normal(0, 0.05, len(p)), 0, 1)
        t = expected_leaf_threshold(smoothed, p)
        expected = np.sum(1 - p)
        assert abs(np.sum(smoothed <= t) - expected) <= 1.5
        assert abs(np.sum(smoothed <= t) - leaf_truth.sum()) < 4 * np.sqrt(np.sum(p * (1 - p)))
    assert expected_leaf_threshold(np.full(10, 0.9), np.ones(10)) == -np.inf  # all wood: no point is leaf
    q = np.r_[np.linspace(0, 1, 101), np.nan, np.nan]
    assert expected_leaf_threshold(q, np.r_[np.full(101, 0.75), np.nan, np.nan]) == pytest.approx(0.25)


def test_threshold_rule_of_a_model_config():
    cfg = yaml.safe_load(MODEL.read_text())
    model = voxel_model_from_config(cfg)
    p, raw = np.linspace(0, 1, 11), np.full(11, 0.7)
    assert leaf_threshold(model, p, raw) == pytest.approx(
        expected_leaf_threshold(p, raw) if cfg.get("threshold_rule") == "expected" else cfg["threshold"])
    fixed = voxel_model_from_config({**cfg, "threshold_rule": "fixed"})
    assert leaf_threshold(fixed, p, raw) == cfg["threshold"]
    with pytest.raises(ValueError, match="threshold_rule"):
        voxel_model_from_config({**cfg, "threshold_rule": "best"})


def unseen_mesh(seed: int, height_m: float = 0.8, species: str = "broadleaf", season: str = "summer"):
    """A sapling grown from ``default_rng(seed)``: the model's fit saplings grow from
    ``stream(2026, "fit-sapling", i)`` (``benchmarks/traits.py generated_clouds``), so none of them."""
    spec = SaplingSpec(height_m=height_m, species=species)
    s = season_variant(grow_sapling("s", spec, np.zeros(3), np.random.default_rng(seed)), season)
    return sapling_mesh(s, 1, np.random.default_rng(seed + 1))


@pytest.fixture(scope="module")
def sapling():
    """An unseen 0.8 m broadleaf (seed 7)."""
    return unseen_mesh(7)


def segment(xyz: np.ndarray):
    """Leaf and ground masks of the default model at its own threshold rule (no leaf-off check)."""
    model = voxel_model_from_config(yaml.safe_load(MODEL.read_text()))
    p, raw, ground = voxel_wood_probabilities(xyz, model, 0.0, float(xyz[:, 2].max()))
    return (p <= leaf_threshold(model, p, raw)) & ~ground, ground


def test_default_model_has_the_flow_features():
    model = voxel_model_from_config(yaml.safe_load(MODEL.read_text()))
    assert model.flow and model.extent and model.threshold_rule == "expected"
    assert "winter" in model.fitted_on
    assert model.stages[0].names == feature_names(model.levels_m, model.radius_factor, extent=True, flow=True)


def test_mixed_model_on_an_unseen_sapling_at_two_densities(sapling):
    """Measured (default model): wood F1 0.80 / 0.81, LWR −9 % / −17 % of truth at 2e4 / 9e4 points per m²
    (truth mesh samples ~3 mm and ~1.6 mm apart), the two LWR 12.5 % apart (mixed_flow_extent.yaml, fixed
    threshold: 0.78 / 0.81, −13 % / −12 %, 1.5 % apart; mixed_flow.yaml 0.76 / 0.82, −21 % / −23 %); floors sit
    below."""
    lwr = []
    for density in (20_000.0, 90_000.0):
        xyz, _, face = sample_surface(sapling, density, np.random.default_rng(9))
        labels = sapling.labels[face]
        leaf, _ = segment(xyz)
        truth = (labels == 1).sum() / (labels == 0).sum()
        lwr.append(leaf.sum() / (~leaf).sum())
        assert wood_scores(leaf, labels)["wood_f1"] > 0.73
        assert abs(lwr[-1] - truth) < 0.25 * truth
    assert abs(lwr[0] - lwr[1]) < 0.15 * min(lwr)  # 4.5x the density moves the LWR by under 15 %


@pytest.mark.parametrize("seed, height_m, species, f1_floor, lwr_tol", [
    (21, 1.6, "broadleaf", 0.82, 0.25),
    (11, 0.5, "broadleaf", 0.72, 0.25),  # small and leafy (true LWR 7.8): the hardest case
    (5, 1.0, "conifer", 0.85, 0.25),  # fixed threshold (mixed_flow_extent.yaml): F1 0.82, LWR −51 %
])
def test_mixed_model_on_unseen_saplings_of_other_heights_and_species(seed, height_m, species, f1_floor, lwr_tol):
    """Wood F1 (and LWR for the broadleaf) against the truth labels of saplings outside the fit set at the
    worlds' 2e4 samples per m². Measured (default model): 1.6 m broadleaf F1 0.87, LWR −11 %; 0.5 m broadleaf
    F1 0.78, LWR −6 %; 1.0 m conifer F1 0.92, LWR +5 %: its needles (2 cm x 2 mm) score P(wood) 0.4-0.6, under a
    fixed threshold they were wood (mixed_flow_extent.yaml: −51 %), the expected leaf count counts them."""
    mesh = unseen_mesh(seed, height_m, species)
    xyz, _, face = sample_surface(mesh, 20_000.0, np.random.default_rng(9))
    labels = mesh.labels[face]
    leaf, _ = segment(xyz)
    assert wood_scores(leaf, labels)["wood_f1"] > f1_floor
    if lwr_tol is not None:
        truth = (labels == 1).sum() / (labels == 0).sum()
        assert abs(leaf.sum() / (~leaf).sum() - truth) < lwr_tol * truth


def test_extent_model_on_an_unseen_sapling(sapling):
    """The opt-in ``mixed_extent.yaml`` (extent and axis-consistency features): measured wood F1 0.72, LWR
    +13 % at 2e4 samples per m²; its features line up with its names."""
    model = voxel_model_from_config(yaml.safe_load((MODEL.parent / "mixed_extent.yaml").read_text()))
    assert model.extent and len(model.stages[0].names) == len(feature_names(model.levels_m, extent=True))
    xyz, _, face = sample_surface(sapling, 20_000.0, np.random.default_rng(9))
    labels = sapling.labels[face]
    p, ground = voxel_wood_probability(xyz, model, 0.0, float(xyz[:, 2].max()))
    leaf = (p <= model.threshold) & ~ground
    truth = (labels == 1).sum() / (labels == 0).sum()
    assert wood_scores(leaf, labels)["wood_f1"] > 0.66
    assert abs(leaf.sum() / (~leaf).sum() - truth) < 0.25 * truth


def test_mixed_model_sets_the_ground_aside(sapling):
    xyz, _, face = sample_surface(sapling, 20_000.0, np.random.default_rng(9))
    labels = sapling.labels[face]
    rng = np.random.default_rng(10)
    xy = rng.uniform(-0.8, 0.8, (40_000, 2))
    ground = np.column_stack([xy, rng.normal(-0.003, 0.002, len(xy))])  # a TLS-like ground under the stem base
    leaf, other = segment(np.vstack([xyz, ground]))
    assert other[len(xyz):].mean() > 0.98 and other[:len(xyz)].mean() < 0.02
    alone, _ = segment(xyz)
    with_ground = leaf[:len(xyz)].sum() / max((~leaf[:len(xyz)] & ~other[:len(xyz)]).sum(), 1)
    assert with_ground == pytest.approx(alone.sum() / (~alone).sum(), rel=0.15)
    assert wood_scores(leaf[:len(xyz)], labels, other_pred=other[:len(xyz)])["wood_f1"] > 0.5


def test_winter_sapling_is_wood():
    """Bare twigs: a low LWR from the voxel rule itself (the bushiness check, 1.66 here, does not fire). Measured
    0.009 (mixed_flow_extent.yaml, fixed threshold: 0.016; its weights with the expected leaf count: 0.100, which
    is why the default model was fitted on bare winter clouds too)."""
    from sapling_jax.traits.leafwood import segment_from_config
    from sapling_jax.traits.measure import skeletonize

    s = season_variant(grow_sapling("s", SaplingSpec(height_m=0.8), np.zeros(3), np.random.default_rng(7)), "winter")
    mesh = sapling_mesh(s, 1, np.random.default_rng(8))
    xyz, _, face = sample_surface(mesh, 40_000.0, np.random.default_rng(9))
    assert (mesh.labels[face] == 0).all()  # bare twigs only
    cfg = yaml.safe_load((MODEL.parents[1] / "default.yaml").read_text())["leaf"]
    cfg.update(model=yaml.safe_load(MODEL.read_text()), threshold="model")
    sk = skeletonize(xyz, yaml.safe_load((MODEL.parents[1] / "skeleton" / "subtree.yaml").read_text()))
    lw = segment_from_config(xyz, cfg, 0.0, float(xyz[:, 2].max()), sk.tree,
                             (sk.contraction.points, sk.contraction.contracted))
    assert lw.lwr < 0.05 and lw.rule == "features"
