"""Bifurcations of the accurate skeleton on needled conifer saplings against the synthetic truth graphs.

Three 0.8 m conifers (``sapling_jax.synth``, summer: needles on) sampled at the synthetic plot's density
(≈ 20 000 points/m², as the plot's conifer s04). Needles are no sheets, so the cloud counts as having no
broad leaves (``max_sheets``) and its thin twigs are frozen at ``σ ≥ 0.7``. Measured: Σ(deg − 2) 102/90
pooled (without the rule 28/90: the contraction retracts the needled twigs). deg3 81/54: a whorl (one truth
node of degree 5–7) is met by its branches at stem nodes 1–3 cm apart, more than the 16 mm junction join.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sapling_jax.synth.mesh import sample_surface
from sapling_jax.synth.sapling import SaplingSpec, grow_sapling, sapling_mesh, sapling_traits, season_variant
from sapling_jax.traits.measure import skeletonize
from sapling_jax.traits.skeleton import LbcParams, _eigen, sample_for_contraction, sheet_share

ACCURATE = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/traits/skeleton/accurate.yaml").read_text())


def conifer(seed: int, density: float = 20_000.0) -> tuple[np.ndarray, dict]:
    s = season_variant(grow_sapling("c", SaplingSpec(height_m=0.8, species="conifer"), np.zeros(3),
                                    np.random.default_rng(seed)), "summer")
    mesh = sapling_mesh(s, 1, np.random.default_rng(seed + 1))
    xyz, _, face = sample_surface(mesh, density, np.random.default_rng(seed + 2))
    return xyz - xyz.mean(axis=0), sapling_traits(s, mesh, mesh.labels[face])


@pytest.fixture(scope="module")
def conifers():
    return [conifer(seed) for seed in range(3)]


def counts(clouds, cfg) -> np.ndarray:
    out = []
    for xyz, t in clouds:
        b = skeletonize(xyz, cfg, height_m=t["height_m"]).bifurcations
        out.append((b.deg3, b.sum, t["bifurcations_deg3"], t["bifurcations_sum"]))
    return np.array(out)


def test_needles_are_not_sheets(conifers):
    for xyz, t in conifers:
        assert t["n_leaves"] > 0
        pts, _ = sample_for_contraction(xyz, LbcParams(down_sample=ACCURATE["down_sample"]))
        assert sheet_share(_eigen(pts, ACCURATE["linear_neighbors"])) < ACCURATE["max_sheets"]


def test_conifer_twigs_are_all_found(conifers):
    c = counts(conifers, ACCURATE)
    deg3, total, t3, tsum = c.sum(axis=0)
    assert abs(total - tsum) <= 0.2 * tsum, c
    assert deg3 >= t3, c  # whorls are split, never merged away
    old = counts(conifers, {**ACCURATE, "max_sheets": None})
    assert old[:, 1].sum() < 0.5 * tsum, old
