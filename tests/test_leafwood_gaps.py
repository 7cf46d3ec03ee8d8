"""Gap closing along the path forest (``features.path_forest``, ``features.close_wood_gaps``, a wood model's
``gap_closing``): the shortest-path forest and the closed gaps of a stem with two twigs against their analytic
answer, and the path context of a previous stage's P; the gap-closing model
(``mixed_flow_extent_winter.yaml`` + ``gap_closing``) and the path context model
(``mixed_flow_extent_winter_path.yaml``) against the truth labels of saplings outside their fit set, beside the
weights without either."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sapling_jax.synth.mesh import sample_surface
from sapling_jax.synth.sapling import SaplingSpec, grow_sapling, sapling_mesh, season_variant
from sapling_jax.traits.features import close_wood_gaps, neighbours, path_forest
from sapling_jax.traits.leafwood import leaf_threshold, voxel_model_from_config, voxel_wood_probabilities
from sapling_jax.traits.segmentation import wood_scores

WOOD = Path(__file__).resolve().parents[1] / "configs" / "traits" / "wood"
STEP = 0.005


def stem_with_twigs():
    """A 0.6 m vertical stem from the origin and two horizontal 0.3 m twigs from z = 0.3 (+x) and z = 0.45
    (−x), points ``STEP`` apart; returns the points and the index ranges of stem, twig +x, twig −x."""
    z = np.arange(0, 0.6 + 1e-9, STEP)
    stem = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    x = np.arange(STEP, 0.3 + 1e-9, STEP)
    a = np.column_stack([x, np.zeros_like(x), np.full_like(x, 0.3)])
    b = np.column_stack([-x, np.zeros_like(x), np.full_like(x, 0.45)])
    n0, n1 = len(stem), len(stem) + len(x)
    return np.vstack([stem, a, b]), np.arange(n0), np.arange(n0, n1), np.arange(n1, n1 + len(x))


def test_path_forest_of_a_stem_with_twigs_runs_to_the_stem_base():
    xyz, stem, a, b = stem_with_twigs()
    pred, root = path_forest(xyz, *neighbours(xyz, 8), 1.5 * STEP)
    assert (root == 0).all() and pred[0] < 0  # one component, rooted at its lowest point
    assert (pred[stem[1:]] == stem[:-1]).all()  # each stem point's parent is the one below it
    # the twigs hang off z = 0.30 and 0.45 (edge cost d²: via z = 0.295 or straight from 0.30 cost the same)
    assert pred[a[0]] in stem[59:62] and (pred[a[1:]] == a[:-1]).all()
    assert pred[b[0]] in stem[89:92] and (pred[b[1:]] == b[:-1]).all()


@pytest.mark.parametrize("gap_m, closed", [(0.084, False), (0.086, True), (1.0, True)])
def test_close_wood_gaps_joins_a_twig_gap_up_to_its_length(gap_m, closed):
    """Wood: the stem and the +x twig but for x = 0.100-0.175 m, so each of those points lies on the path
    between the wood points at x = 0.095 and 0.180, d↓ + d↑ = 0.085 m: closed iff ``gap_m`` ≥ 0.085. The −x
    twig has no wood beyond the stem (a leaf's path to the stem) and stays as it is at any length."""
    xyz, stem, a, b = stem_with_twigs()
    pred, _ = path_forest(xyz, *neighbours(xyz, 8), 1.5 * STEP)
    gap = a[(xyz[a, 0] > 0.0975) & (xyz[a, 0] < 0.1775)]
    assert len(gap) == 16
    wood = np.zeros(len(xyz), dtype=bool)
    wood[stem] = wood[a] = True
    wood[gap] = False
    out = close_wood_gaps(wood, pred, xyz, gap_m)
    assert out[wood].all()
    assert (out[gap] == closed).all()
    assert not out[b].any()


def test_path_context_of_a_twig_gap_is_the_decayed_wood_on_both_sides():
    """``P`` = 1 on the stem and the +x twig but for its gap x = 0.100-0.175 m, 0 there and on the −x twig: at a
    gap point ``x`` the weighted max up the path is ``exp(−(x − 0.095)/ℓ)``, down ``exp(−(0.180 − x)/ℓ)``, the
    bridge their min; the −x twig has nothing beyond it (bridge 0); the stem's ancestors are all wood."""
    from sapling_jax.traits.features import path_context

    xyz, stem, a, b = stem_with_twigs()
    pred, _ = path_forest(xyz, *neighbours(xyz, 8), 1.5 * STEP)
    p = np.zeros(len(xyz))
    p[stem] = p[a] = 1.0
    gap = a[(xyz[a, 0] > 0.0975) & (xyz[a, 0] < 0.1775)]
    p[gap] = 0.0
    ell = 0.02
    ctx = path_context(p, pred, xyz, (ell,))
    x = xyz[gap, 0]
    up, down = np.exp(-(x - 0.095) / ell), np.exp(-(0.18 - x) / ell)
    assert ctx[gap, 1] == pytest.approx(down, rel=1e-6)
    assert ctx[gap, 2] == pytest.approx(np.minimum(up, down), rel=1e-6)
    assert (ctx[b, 2] == 0).all() and (ctx[b, 1] == 0).all()
    assert ctx[stem[1:], 0] == pytest.approx(1.0)


def test_gap_closing_config_is_checked_and_off_by_default():
    cfg = yaml.safe_load((WOOD / "mixed_flow_extent_winter.yaml").read_text())
    assert voxel_model_from_config(cfg).gap_m == 0.0
    assert voxel_model_from_config({**cfg, "gap_closing": {"p_wood": 0.8, "length_m": 0.16}}).gap_m == 0.16
    with pytest.raises(ValueError, match="gap_closing"):
        voxel_model_from_config({**cfg, "gap_closing": {"p_wood": 1.5, "length_m": 0.16}})


@pytest.mark.parametrize("seed, height_m", [(21, 1.6), (13, 1.2)])
def test_gap_closing_and_path_context_find_more_twigs_on_unseen_saplings(seed, height_m):
    """Wood F1 against the truth labels of broadleaves outside the fit set (grown from ``default_rng(seed)``) at
    the worlds' 2e4 samples per m²: the previous default's weights without and with gap closing, and the path
    context model (refitted, gap closing too). Measured: 1.6 m F1 0.868 / 0.890 / 0.889, 1.2 m 0.843 / 0.862 /
    0.863, LWR within 1 % of each other (−11 %, −4/−5 %); (a 0.5 m one, seed 11: 0.777 / 0.763 / 0.778)."""
    s = season_variant(grow_sapling("s", SaplingSpec(height_m=height_m), np.zeros(3), np.random.default_rng(seed)),
                       "summer")
    mesh = sapling_mesh(s, 1, np.random.default_rng(seed + 1))
    xyz, _, face = sample_surface(mesh, 20_000.0, np.random.default_rng(9))
    labels = mesh.labels[face]
    truth = (labels == 1).sum() / (labels == 0).sum()
    f1 = []
    winter = yaml.safe_load((WOOD / "mixed_flow_extent_winter.yaml").read_text())
    path = yaml.safe_load((WOOD / "mixed_flow_extent_winter_path.yaml").read_text())
    for cfg in (winter, {**winter, "gap_closing": {"p_wood": 0.8, "length_m": 0.16}}, path):
        model = voxel_model_from_config(cfg)
        p, raw, ground = voxel_wood_probabilities(xyz, model, 0.0, float(xyz[:, 2].max()))
        leaf = (p <= leaf_threshold(model, p, raw)) & ~ground
        f1.append(wood_scores(leaf, labels)["wood_f1"])
        assert abs(leaf.sum() / (~leaf).sum() - truth) < 0.25 * truth
    assert min(f1[1:]) > f1[0] + 0.01 and min(f1[1:]) > 0.85


def test_path_context_model_needs_the_forest():
    """``mixed_flow_extent_winter_path.yaml``: its second stage reads the first stage's P along the path forest
    (``classifier.path_context_names`` last) and closes gaps; without the forest the cascade refuses."""
    from sapling_jax.traits.classifier import cascade_probability, path_context_names, uses_path_context

    model = voxel_model_from_config(yaml.safe_load((WOOD / "mixed_flow_extent_winter_path.yaml").read_text()))
    assert not uses_path_context(model.stages[0]) and uses_path_context(model.stages[1])
    assert model.stages[1].names[-len(path_context_names()):] == path_context_names()
    assert model.gap_m == pytest.approx(0.16) and model.gap_p_wood == pytest.approx(0.8)
    xyz, *_ = stem_with_twigs()
    f = np.zeros((len(xyz), len(model.stages[0].names)))
    with pytest.raises(ValueError, match="forest"):
        cascade_probability(model.stages, f, xyz, neighbours(xyz, 64)[1])


def test_traits_default_is_the_path_context_model():
    defaults = yaml.safe_load((WOOD.parent / "default.yaml").read_text())["defaults"]
    assert {"wood@leaf.model": "mixed_flow_extent_winter_path"} in defaults
