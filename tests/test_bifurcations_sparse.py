"""Bifurcations of the accurate skeleton on clouds without broad leaves, against the synthetic truth graphs.

Bare winter: three 0.6 m broadleaf saplings in their winter variant sampled at the synthetic plot's winter
density (18 000 points/m² of bark: 540–650 points, as the plot's s01 winter). Bare twigs are thinner than
the 8 mm voxel, so they are already their own skeleton; a cloud without broad leaves (``max_sheets``) has
every point with ``σ ≥ 0.7`` frozen. Measured: deg3 31/37 and Σ(deg − 2) 36/37 pooled (without the rule 9/37, 10/37).

Conifer: three 0.8 m needled conifers (summer) at ≈ 20 000 points/m² (as the plot's conifer s04). Needles
are no sheets, so the same rule applies. Measured: Σ(deg − 2) 102/90 pooled (without the rule 28/90: the
contraction retracts the needled twigs). deg3 84/54 (``match_junctions`` at 4 cm against the truth graph):
17 split (a whorl, one truth node of degree 5–7, met by its branches at nodes up to 7 cm apart), 23 false
(needled spurs and links between neighbouring needled branches, no truth node near) and 6 missed. Twigs under
6.4 cm of needle-only nodes pruned (``spur_leaf_share`` 0.9, ``spur_max_voxels`` 8): with the truth leaf labels
deg3 68/54, 13 split, 13 false, 8 missed; with the traits' wood model's leaf mask (what ``measure_traits``
uses) 70/54, 12 split, 19 false, 9 missed (3 true junctions lost: the model calls the wood of some needled twigs
leaf).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sapling_jax.synth.mesh import sample_surface
from sapling_jax.synth.sapling import (
    LEAF,
    SaplingSpec,
    graph_in_W,
    grow_sapling,
    sapling_mesh,
    sapling_traits,
    season_variant,
)
from sapling_jax.traits.bifurcations import bifurcation_points, match_junctions
from sapling_jax.traits.height import stem_height
from sapling_jax.traits.measure import leaf_points, skeletonize
from sapling_jax.traits.skeleton import LbcParams, _eigen, linear_points, linearity, sample_for_contraction, sheet_share

ACCURATE = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/traits/skeleton/accurate.yaml").read_text())


def truth_cloud(spec: SaplingSpec, season: str, seed: int, density: float) -> tuple[np.ndarray, dict]:
    """Surface samples of a generated sapling (centred) and its truth traits, with its points' ``leaf`` mask and
    its branch nodes of degree >= 3 (``junctions``, same frame)."""
    s = season_variant(grow_sapling("s", spec, np.zeros(3), np.random.default_rng(seed)), season)
    mesh = sapling_mesh(s, 1, np.random.default_rng(seed + 1))
    xyz, _, face = sample_surface(mesh, density, np.random.default_rng(seed + 2))
    centre = xyz.mean(axis=0)
    junctions = graph_in_W(s)["nodes_xyz"][s.graph.degree() >= 3] - centre
    return xyz - centre, {**sapling_traits(s, mesh, mesh.labels[face]), "leaf": mesh.labels[face] == LEAF,
                          "junctions": junctions}


@pytest.fixture(scope="module")
def winter():
    return [truth_cloud(SaplingSpec(height_m=0.6), "winter", seed, 18_000.0) for seed in range(3)]


@pytest.fixture(scope="module")
def conifers():
    return [truth_cloud(SaplingSpec(height_m=0.8, species="conifer"), "summer", seed, 20_000.0) for seed in range(3)]


def counts(clouds, cfg) -> np.ndarray:
    out = []
    for xyz, t in clouds:
        b = skeletonize(xyz, cfg, height_m=t["height_m"]).bifurcations
        out.append((b.deg3, b.sum, t["bifurcations_deg3"], t["bifurcations_sum"]))
    return np.array(out)


def test_bare_winter_bifurcations_near_truth(winter):
    c = counts(winter, ACCURATE)
    assert all(t["n_leaves"] == 0 for _, t in winter)
    deg3, total, t3, tsum = c.sum(axis=0)
    assert abs(total - tsum) <= 0.1 * tsum, c  # Σ(deg − 2) = tips − 1: every twig found
    assert abs(deg3 - t3) <= 0.25 * t3, c  # a few twigs leave next to each other and are joined (16 mm)
    assert np.all(np.abs(c[:, 1] - c[:, 3]) <= 0.25 * c[:, 3]), c


def test_without_the_leaf_off_rule_bare_twigs_are_contracted_away(winter):
    c = counts(winter, {**ACCURATE, "max_sheets": None})
    assert c[:, 1].sum() < 0.5 * c[:, 3].sum(), c


def twig_and_leaf_points(rng: np.random.Generator, n_leaves: int) -> tuple[np.ndarray, np.ndarray]:
    """Bent twigs (points 8 mm apart, 3 mm jitter: voxel means of a thin twig) and flat 4 × 2 cm leaves (3 mm grid)."""
    twigs = []
    for k in range(6):
        s = np.arange(0.0, 0.3, 0.008)
        a = 2 * np.pi * k / 6
        axis = np.stack([np.cos(a) * s, np.sin(a) * s, 0.5 * s + 0.05 * np.sin(20 * s)], axis=1)
        twigs.append(axis + rng.normal(0.0, 0.003, axis.shape))
    twig = np.concatenate(twigs)
    u, v = np.meshgrid(np.arange(0, 0.04, 0.003), np.arange(0, 0.02, 0.003))
    leaf = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1)
    leaves = [leaf + rng.uniform(-0.3, 0.3, 3) for _ in range(n_leaves)]
    xyz = np.concatenate([twig, *leaves]) if leaves else twig
    return xyz, np.arange(len(xyz)) < len(twig)


def test_leaf_off_threshold_holds_only_where_curves_dominate():
    rng = np.random.default_rng(0)
    bare, is_twig = twig_and_leaf_points(rng, 0)
    strict = linear_points(bare, 10, 0.9)
    frozen = linear_points(bare, 10, 0.9, max_sheets=0.225, bare_tau=0.7)
    assert np.array_equal(frozen, linearity(bare, 10) >= 0.7) and frozen.sum() > strict.sum()
    leafy, is_twig = twig_and_leaf_points(rng, 60)
    assert (linearity(leafy, 10)[~is_twig] >= 0.7).mean() > 0.1  # leaf edges are linear enough for τ = 0.7 ...
    frozen = linear_points(leafy, 10, 0.9, max_sheets=0.225, bare_tau=0.7)
    assert np.array_equal(frozen, linear_points(leafy, 10, 0.9))  # ... so with leaves present τ stays 0.9
    assert not frozen[~is_twig].any() and frozen[is_twig].mean() > 0.5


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


def test_a_noisy_cloud_without_sheets_or_curves_keeps_the_strict_threshold():
    """A NeRF-like export: the same twigs and leaves blurred by 1 cm noise have neither sheets nor curves, so the
    low threshold must not hold (it multiplied the demo NeRF clouds' bifurcations by 5–8)."""
    rng = np.random.default_rng(1)
    xyz, _ = twig_and_leaf_points(rng, 60)
    noisy = xyz + rng.normal(0.0, 0.01, xyz.shape)
    ev = _eigen(noisy, 10)
    sigma = ev[:, 0] / ev.sum(axis=1)
    assert sheet_share(ev) < ACCURATE["max_sheets"] and np.mean(sigma >= ACCURATE["bare_freeze"]) < 0.2
    gated = linear_points(noisy, 10, 0.9, ACCURATE["max_sheets"], ACCURATE["bare_freeze"], ACCURATE["min_curves"])
    assert np.array_equal(gated, linear_points(noisy, 10, 0.9))
    bare, _ = twig_and_leaf_points(rng, 0)
    gated = linear_points(bare, 10, 0.9, ACCURATE["max_sheets"], ACCURATE["bare_freeze"], ACCURATE["min_curves"])
    assert np.array_equal(gated, linearity(bare, 10) >= ACCURATE["bare_freeze"])


def junction_errors(clouds, cfg, leaf) -> np.ndarray:
    """Pooled (deg3, split, false, missed) at 4 cm against the truth junctions; ``leaf(xyz, t)``: the leaf mask."""
    out = np.zeros(4, dtype=np.int64)
    for xyz, t in clouds:
        sk = skeletonize(xyz, cfg, height_m=t["height_m"], leaf=leaf(xyz, t))
        m = match_junctions(bifurcation_points(sk.tree, sk.join_m), t["junctions"], 0.04)
        out += (sk.bifurcations.deg3, m.split, m.false, m.missed)
    return out


def traits_leaf_config() -> dict:
    """The ``features`` leaf rule with the voxel wood model the traits used when this was measured."""
    model = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/traits/wood/mixed_flow_extent.yaml")
                           .read_text())
    return {"rule": "features", "threshold": "model", "model": model}


def test_needle_spurs_are_pruned_without_losing_true_junctions(conifers):
    t3 = sum(t["bifurcations_deg3"] for _, t in conifers)
    assert (ACCURATE["spur_leaf_share"], ACCURATE["spur_max_voxels"]) == (0.9, 8)
    before = junction_errors(conifers, ACCURATE, lambda xyz, t: None)
    truth = junction_errors(conifers, ACCURATE, lambda xyz, t: t["leaf"])
    lcfg = traits_leaf_config()
    model = junction_errors(conifers, ACCURATE, lambda xyz, t: leaf_points(xyz, lcfg, stem_height(xyz)))
    for after in (truth, model):
        assert after[0] < before[0] and after[0] >= t3, (before, after, t3)  # fewer, whorls still split
        assert after[2] < before[2] and after[1:].sum() < before[1:].sum(), (before, after)
    assert truth[2] <= 0.7 * before[2] and truth[3] <= before[3] + 2, (before, truth)  # false go, true stay


def test_needle_spur_pruning_leaves_bare_twigs_alone(winter):
    """Bare winter clouds are clouds of curves too: a leaf mask that marks nothing must not prune their twigs as
    spurs, and neither must the wood model's (bare twigs are wood). Such a mask makes the cloud leaf-off
    (``leafoff_share``, its own freeze and pruning), so the spur pruning is compared with the leaf-off point off;
    with it on, the count is no further from the truth and no more truth junctions are missed (2026-12-25: 31 and
    31 of 37, missed 4 -> 1: these 0.6 m saplings' undercount is junctions closer than the join distance)."""
    lcfg = traits_leaf_config()
    spurs_only = {**ACCURATE, "leafoff_share": None}
    before = junction_errors(winter, spurs_only, lambda xyz, t: None)
    assert np.array_equal(junction_errors(winter, spurs_only, lambda xyz, t: t["leaf"]), before)
    after = junction_errors(winter, spurs_only, lambda xyz, t: leaf_points(xyz, lcfg, stem_height(xyz)))
    assert abs(after[0] - before[0]) <= 1 and after[3] <= before[3] + 1, (before, after)
    leaf_off = junction_errors(winter, ACCURATE, lambda xyz, t: t["leaf"])
    truth = sum(t["bifurcations_deg3"] for _, t in winter)
    assert abs(leaf_off[0] - truth) <= abs(before[0] - truth) and leaf_off[3] <= before[3], (before, leaf_off, truth)
