"""Bifurcations of the accurate skeleton against the synthetic saplings' truth graphs (``sapling_jax.synth``).

Four leafy 0.6 m broadleaf saplings sampled at the synthetic plot's density (about 6000 points, as the plot's
s01). Small saplings have 10–17 branch points, so one twig more or less is 6–10 %: the pooled count is held to
±10 % of the truth and each sapling to ±35 % (measured: 18/16, 11/14, 13/10, 12/17).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from sapling_jax.synth.mesh import sample_surface
from sapling_jax.synth.sapling import SaplingSpec, grow_sapling, sapling_mesh, sapling_traits, season_variant
from sapling_jax.traits.measure import skeletonize

ACCURATE = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/traits/skeleton/accurate.yaml").read_text())


def leafy_sapling(seed: int, n_points: int = 6000) -> tuple[np.ndarray, dict]:
    s = season_variant(grow_sapling("s", SaplingSpec(height_m=0.6), np.zeros(3), np.random.default_rng(seed)),
                       "summer")
    mesh = sapling_mesh(s, 1, np.random.default_rng(seed + 1))
    xyz, _, face = sample_surface(mesh, n_points / mesh.face_areas().sum(), np.random.default_rng(seed + 2))
    return xyz, sapling_traits(s, mesh, mesh.labels[face])


def test_leafy_bifurcations_pooled_within_10_percent_of_truth():
    measured, truth = [], []
    for seed in range(4):
        xyz, t = leafy_sapling(seed)
        sk = skeletonize(xyz - xyz.mean(axis=0), ACCURATE, height_m=t["height_m"])
        measured.append(sk.bifurcations.deg3)
        truth.append(t["bifurcations_deg3"])
    measured, truth = np.array(measured), np.array(truth)
    assert abs(measured.sum() - truth.sum()) <= 0.1 * truth.sum(), (measured, truth)
    assert np.all(np.abs(measured - truth) <= 0.35 * truth), (measured, truth)
