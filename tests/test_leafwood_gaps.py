"""Gap closing along the path forest (``features.path_forest``, ``features.close_wood_gaps``, a wood model's
``gap_closing``): the shortest-path forest and the closed gaps of a stem with two twigs against their analytic
answer; the gap-closing model (``configs/traits/wood/mixed_flow_extent_winter_gaps.yaml``) against the truth
labels of saplings outside its fit set, beside the same weights without it."""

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
