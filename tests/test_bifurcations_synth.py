"""Bifurcations of the accurate skeleton against the synthetic saplings' truth graphs (``sapling_jax.synth``).

Four leafy 0.6 m broadleaf saplings sampled at the synthetic plot's density (about 6000 points, as the plot's
s01). Small saplings have 10–17 branch points, so one twig more or less is 6–10 %; and the count moves with the
order of the points handed to the Laplacian build and with the machine's float rounding (the same commit gave
18/16, 11/14, 13/10, 12/17 on one machine, 18, 12, 16, 12 on another; OPENBLAS_CORETYPE=Sandybridge 17, 12, 16, 11).
So each sapling is measured in three point orders (input, random 1, random 2): the pooled mean count is held to
±10 % of the truth, each order's pooled count to ±15 %, each sapling's mean to ±60 % (2026-12-25, AMD EPYC:
orders 58 / 51 / 58 of 57, saplings' means 17 / 11.3 / 14.7 / 12 of 16 / 14 / 10 / 17).

Four bare winter saplings (0.8-2.4 m, all wood) at the leaf-off operating point (``leafoff_*`` in the config,
:func:`sapling_jax.traits.measure.leaf_off_cloud`): 2026-12-25 25 / 35.5 / 50 / 83.5 of 26 / 35 / 46 / 85 over two
orders; without it 18 / 28 / 23 / 70 in the input order (a height-scaled pruning and a 10-neighbour freeze that
contracts the last twigs into their parents).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sapling_jax.synth.mesh import sample_surface
from sapling_jax.synth.sapling import SaplingSpec, grow_sapling, sapling_mesh, sapling_traits, season_variant
from sapling_jax.traits.measure import leaf_off_cloud, skeletonize

ACCURATE = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/traits/skeleton/accurate.yaml").read_text())


def leafy_sapling(seed: int, n_points: int = 6000) -> tuple[np.ndarray, dict]:
    s = season_variant(grow_sapling("s", SaplingSpec(height_m=0.6), np.zeros(3), np.random.default_rng(seed)),
                       "summer")
    mesh = sapling_mesh(s, 1, np.random.default_rng(seed + 1))
    xyz, _, face = sample_surface(mesh, n_points / mesh.face_areas().sum(), np.random.default_rng(seed + 2))
    return xyz, sapling_traits(s, mesh, mesh.labels[face])


ORDERS = [{"point_order": "input"}, {"point_order": "random", "order_seed": 1},
          {"point_order": "random", "order_seed": 2}]


def test_leafy_bifurcations_pooled_within_10_percent_of_truth():
    measured, truth = [], []  # measured: (sapling, order)
    for seed in range(4):
        xyz, t = leafy_sapling(seed)
        measured.append([skeletonize(xyz - xyz.mean(axis=0), {**ACCURATE, **o}, height_m=t["height_m"])
                         .bifurcations.deg3 for o in ORDERS])
        truth.append(t["bifurcations_deg3"])
    measured, truth = np.array(measured, float), np.array(truth, float)
    assert abs(measured.mean(axis=1).sum() - truth.sum()) <= 0.1 * truth.sum(), (measured, truth)
    assert np.all(np.abs(measured.sum(axis=0) - truth.sum()) <= 0.15 * truth.sum()), (measured, truth)
    assert np.all(np.abs(measured.mean(axis=1) - truth) <= 0.6 * truth), (measured, truth)


def bare_sapling(seed: int, height_m: float, density_per_m2: float = 20_000.0) -> tuple[np.ndarray, dict]:
    """A winter (leafless) sapling sampled at the synthetic worlds' truth density."""
    s = season_variant(grow_sapling("s", SaplingSpec(height_m=height_m), np.zeros(3), np.random.default_rng(seed)),
                       "winter")
    mesh = sapling_mesh(s, 1, np.random.default_rng(seed + 1))
    xyz, _, face = sample_surface(mesh, density_per_m2, np.random.default_rng(seed + 2))
    return xyz - xyz.mean(axis=0), sapling_traits(s, mesh, mesh.labels[face])


def test_leaf_off_bifurcations_within_10_percent_of_truth():
    measured, without, truth = [], [], []
    for seed, height in ((20, 0.8), (23, 1.2), (21, 1.6), (22, 2.4)):
        xyz, t = bare_sapling(seed, height)
        wood = np.zeros(len(xyz), dtype=bool)  # the leaf mask of a leaf-off cloud: no leaf
        sks = [skeletonize(xyz, {**ACCURATE, **o}, height_m=t["height_m"], leaf=wood) for o in ORDERS[:2]]
        assert all(sk.contraction.leaf_off and "(leaf-off)" in sk.prune_length_method for sk in sks)
        measured.append([sk.bifurcations.deg3 for sk in sks])
        without.append(skeletonize(xyz, {**ACCURATE, "leafoff_share": None}, height_m=t["height_m"], leaf=wood)
                       .bifurcations.deg3)
        truth.append(t["bifurcations_deg3"])
    measured, without, truth = np.array(measured, float), np.array(without, float), np.array(truth, float)
    assert abs(measured.mean(axis=1).sum() - truth.sum()) <= 0.1 * truth.sum(), (measured, truth)
    assert np.all(np.abs(measured.mean(axis=1) - truth) <= 0.2 * truth), (measured, truth)
    assert without.sum() < 0.85 * truth.sum(), (without, truth)  # the leaf-off point is what gets it there


def test_leaf_off_needs_a_mask_with_almost_no_leaf():
    cfg = {"leafoff_share": 0.1}
    assert leaf_off_cloud(cfg, lambda: np.r_[np.zeros(95, bool), np.ones(5, bool)])
    assert not leaf_off_cloud(cfg, lambda: np.r_[np.zeros(70, bool), np.ones(30, bool)])  # a needled conifer
    assert not leaf_off_cloud(cfg, lambda: None)  # no wood model: no mask
    assert not leaf_off_cloud({"leafoff_share": None}, lambda: np.zeros(10, bool))
    with pytest.raises(ValueError, match="leafoff_share must be"):
        leaf_off_cloud({"leafoff_share": "abc"}, lambda: np.zeros(10, bool))
