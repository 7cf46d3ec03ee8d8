"""Traits against the synthetic world's ground truth (``tiny``: one 0.9 m broadleaf, summer and winter)."""

from __future__ import annotations

import json

import pytest

from sapling_jax.io import read_cloud
from sapling_jax.traits.measure import measure_traits
from sapling_jax.traits.segmentation import wood_scores

FAST = {"segmentation": {"down_sample": 0.004}}


@pytest.fixture(scope="module")
def measured(tiny_world):
    gt = tiny_world / "ground_truth"
    world = json.loads((gt / "world.json").read_text())
    out = {}
    for sap in world["saplings"]:
        ground_z = sap["position_W"][2]  # the plot map's ground under the sapling
        for season_dir in sorted((gt / "saplings" / sap["id"]).iterdir()):
            if not (season_dir / "cloud.ply").exists():
                continue
            cloud = read_cloud(season_dir / "cloud.ply")
            truth = json.loads((season_dir / "traits.json").read_text())
            out[(sap["id"], season_dir.name)] = (cloud, truth, measure_traits(cloud, {**FAST, "ground_z": ground_z}))
    assert {season for _, season in out} >= {"summer", "winter"}
    return out


def test_height_within_2cm_of_truth(measured):
    for key, (_, truth, t) in measured.items():
        assert abs(t.height.height_m - truth["height_m"]) < 0.02, key


def test_winter_leaf_off_lwr_near_zero_and_below_summer(measured):
    lwr = {}
    for (sid, season), (cloud, truth, t) in measured.items():
        lwr[sid, season] = t.leaf_wood.lwr
        if season == "winter":
            assert truth["n_leaf"] == 0
            assert t.leaf_wood.lwr < 0.05
            assert wood_scores(t.leaf_wood.leaf, cloud.labels)["wood_recall"] > 0.95
    for sid, season in lwr:
        if season == "winter" and (sid, "summer") in lwr:
            assert lwr[sid, "summer"] > lwr[sid, "winter"]
