"""Cloud vs reference: cropping to the sapling box, metrics from eval.cloud_metrics, traits side by side."""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.io import Cloud, InputError
from sapling_jax.traits.compare import compare_geometry, crop, sapling_box, traits_table
from sapling_jax.traits.measure import measure_traits


def test_crop_removes_neighbours_outside_the_box():
    rng = np.random.default_rng(0)
    sapling = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 1.0], (2000, 3))
    neighbour = sapling + [2.0, 0.0, 0.0]  # another tree 2 m away in the TLS scan
    cloud = Cloud(sapling + rng.normal(0, 0.003, sapling.shape))
    alone = compare_geometry(cloud, Cloud(sapling), sapling_box(cloud.xyz))
    scan = compare_geometry(cloud, Cloud(np.vstack([sapling, neighbour])), sapling_box(cloud.xyz))
    assert scan == alone  # the neighbour is cropped away: identical metrics
    assert scan["n_ref"] == 2000 and scan["fscore@0.05"] == 1.0
    assert 0.001 < scan["accuracy_m"] < 0.006  # 3 mm noise per axis: mean 3D distance ≈ 4.8 mm minus matching
    box = sapling_box(cloud.xyz, margin_m=0.0)
    assert len(crop(cloud, box)) == len(cloud)
    with pytest.raises(InputError, match="no points inside"):
        compare_geometry(cloud, Cloud(neighbour), box)


def test_traits_table_side_by_side():
    rng = np.random.default_rng(1)
    t = rng.uniform(0, 2 * np.pi, 3000)
    z = rng.uniform(0, 0.8, 3000)
    stem = np.c_[0.01 * np.cos(t), 0.01 * np.sin(t), z]
    cfg = {"segmentation": {"down_sample": 0.01}}
    a = measure_traits(Cloud(stem), cfg, name="nerf")
    b = measure_traits(Cloud(stem[z < 0.6]), cfg, name="tls")
    table = traits_table({"nerf": a, "tls": b})
    assert table["height_m"]["nerf"] == pytest.approx(0.8, abs=0.005)
    assert table["height_m"]["tls"] == pytest.approx(0.6, abs=0.005)
    assert set(table) >= {"bifurcations_deg3", "lwr", "n_points"}
