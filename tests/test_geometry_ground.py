"""The LiDAR map's ground grid against an analytic terrain, and the export's below-ground crop."""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry import ground_grid, local_ground
from sapling_jax.io import Cloud
from sapling_jax.nerf.export import drop_below_ground


def _terrain(xy):
    return 0.1 * xy[:, 0] - 0.05 * xy[:, 1] + 0.03 * np.sin(2.0 * xy[:, 0])


def _map(rng):
    xy = rng.uniform(-3, 3, (60_000, 2))
    ground = np.c_[xy, _terrain(xy) + rng.normal(0, 0.01, len(xy))]
    # a dense bush 0.6 m across whose foliage hides the ground under it, and a 1.2 m trunk
    bush_xy = rng.normal([1.0, -1.0], 0.15, (8000, 2))
    bush = np.c_[bush_xy, _terrain(bush_xy) + rng.uniform(0.2, 0.8, len(bush_xy))]
    hidden = np.linalg.norm(ground[:, :2] - [1.0, -1.0], axis=1) < 0.3
    trunk = np.c_[rng.normal(0, 0.03, (3000, 2)), rng.uniform(0, 1.2, 3000)]
    return np.concatenate([ground[~hidden], bush, trunk])


def test_ground_grid_follows_the_terrain_under_a_bush_and_a_trunk():
    rng = np.random.default_rng(0)
    g = ground_grid(_map(rng), cell_m=0.25)
    q = rng.uniform(-2.8, 2.8, (2000, 2))
    err = g.height_at(q) - _terrain(q)
    # the lower envelope sits a little under the terrain (slope over the 3x3 window), never on the foliage
    assert np.all(err < 0.02) and np.median(err) > -0.08
    under_bush = np.array([[1.0, -1.0], [1.1, -0.9]])
    assert np.all(g.height_at(under_bush) - _terrain(under_bush) < 0.02)


def test_points_under_the_ground_are_dropped_and_the_rest_kept():
    rng = np.random.default_rng(1)
    g = ground_grid(_map(rng), cell_m=0.25)
    xy = rng.uniform(-1, 1, (3000, 2))
    above = np.c_[xy, _terrain(xy) + rng.uniform(0.0, 1.0, len(xy))]
    below = np.c_[xy[:500], _terrain(xy[:500]) - rng.uniform(0.2, 0.5, 500)]  # density seen "through" the ground
    kept = drop_below_ground(Cloud(np.concatenate([above, below])), g, tol=0.05)
    assert len(kept) == len(above)
    np.testing.assert_array_equal(np.sort(kept.xyz[:, 2]), np.sort(above[:, 2]))


def test_local_ground_is_unbiased_where_the_envelope_reads_low():
    """The height trait's ground: the envelope sits ~2σ + slope × 1.5 cells under the terrain; the plane through
    the ground returns around a point is within millimetres of it, at the trunk and beside the bush too."""
    rng = np.random.default_rng(2)
    xyz = _map(rng)
    g = ground_grid(xyz, cell_m=0.25)
    q = rng.uniform(-2.0, 2.0, (40, 2))
    envelope = g.height_at(q) - _terrain(q)
    local = np.array([local_ground(xyz, p, g).z for p in q]) - _terrain(q)
    assert np.median(envelope) < -0.03  # the bias this replaces
    assert np.max(np.abs(local)) < 0.008 and abs(np.median(local)) < 0.002
    at_trunk = local_ground(xyz, np.zeros(2), g)
    assert abs(at_trunk.z - _terrain(np.zeros((1, 2)))[0]) < 0.005 and "plane" in at_trunk.method
    assert 0.005 <= at_trunk.rms_m < 0.02 and at_trunk.n_points >= 30
    beside = np.array([[0.3, -0.2]])  # the plane carries the slope a few decimetres away
    assert abs(at_trunk.height_at(beside)[0] - _terrain(beside)[0]) < 0.01


def test_local_ground_grows_its_disc_then_falls_back_to_the_envelope():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-3, 3, (4000, 2))  # sparse: ~110 returns / m²
    xyz = np.c_[xy, _terrain(xy) + rng.normal(0, 0.01, len(xy))]
    lg = local_ground(xyz, np.array([0.5, 0.5]), radius_m=0.1)
    assert lg.radius_m > 0.1 and lg.n_points >= 30
    assert abs(lg.z - _terrain(np.array([[0.5, 0.5]]))[0]) < 0.008
    few = xyz[np.linalg.norm(xyz[:, :2] - [2.0, 2.0], axis=1) < 0.15]  # a handful of returns only
    lg = local_ground(np.concatenate([few, [[np.nan, 0.0, 0.0]]]), np.array([2.0, 2.0]))
    assert "lower envelope" in lg.method and "too few" in lg.method and np.isfinite(lg.z)


def test_the_export_records_the_ground_at_the_stem_base_in_frame_coordinates():
    """``export.json``'s ``ground_z`` (the height trait's ground) is the terrain at the exported stem, 7 cm off
    the box centre here, plus the frame offset; the envelope's height is recorded beside it, lower."""
    from omegaconf import OmegaConf

    from experiments.export import ground_record

    rng = np.random.default_rng(4)
    xyz = _map(rng)
    offset = np.array([600_000.0, 5_700_000.0, 80.0])  # UTM-like frame origin
    stem_xy = np.array([0.07, 0.0])
    xy = rng.uniform(-0.6, 0.6, (3000, 2))
    z = rng.uniform(0.0, 1.0, 400)
    stem = np.c_[stem_xy + rng.normal(0, 0.005, (400, 2)), _terrain(np.tile(stem_xy, (400, 1))) + z]
    local = Cloud(np.concatenate([np.c_[xy, _terrain(xy)], stem]))
    g = ground_grid(xyz, cell_m=0.25)
    rec = ground_record(local, xyz, g, [[-0.7, -0.7, -0.2], [0.7, 0.7, 1.2]], offset, OmegaConf.create({}))
    truth = _terrain(stem_xy[None])[0] + offset[2]
    assert rec["ground_at"] == "stem base"
    assert np.abs(np.asarray(rec["ground_xy"]) - offset[:2] - stem_xy).max() < 0.02
    assert abs(rec["ground_z"] - truth) < 0.006 and rec["ground_envelope_z"] < rec["ground_z"] - 0.01
    assert rec["ground_method"].startswith("plane")


def test_the_traits_stage_reads_the_map_ground_at_a_tls_columns_stem(tmp_path):
    """A TLS-like column on the slope (ground all around the stem, 7 cm off the column's centre) in UTM-sized
    coordinates: ``traits ground=MAP`` reads the map's ground at the stem, within 6 mm, where the column's lowest
    point (the old "cloud's base") lies > 5 cm under it."""
    from experiments.traits import map_ground
    from sapling_jax.io import write_cloud

    rng = np.random.default_rng(5)
    offset = np.array([600_000.0, 5_700_000.0, 80.0])
    stem_xy = np.array([0.07, 0.0])
    xy = rng.uniform(-0.8, 0.8, (6000, 2))
    stem = np.c_[stem_xy + rng.normal(0, 0.005, (400, 2)), _terrain(np.tile(stem_xy, (400, 1)))
                 + rng.uniform(0.0, 1.0, 400)]
    column = np.concatenate([np.c_[xy, _terrain(xy) + rng.normal(0, 0.003, len(xy))], stem]) + offset
    write_cloud(tmp_path / "tls.ply", Cloud(column))
    write_cloud(tmp_path / "map.ply", Cloud(_map(rng) + offset))
    rec = map_ground(tmp_path / "tls.ply", tmp_path / "map.ply", offset[:2])
    truth = _terrain(stem_xy[None])[0] + offset[2]
    assert rec["ground_at"] == "stem base" and abs(rec["ground_z"] - truth) < 0.006
    assert np.abs(np.asarray(rec["ground_xy"]) - offset[:2] - stem_xy).max() < 0.02
    assert column[:, 2].min() < truth - 0.05  # what the height was measured from before
    own = map_ground(tmp_path / "tls.ply", tmp_path / "tls.ply", offset[:2])  # the scan as its own map
    assert own["ground_at"] == "stem base" and abs(own["ground_z"] - truth) < 0.004


def test_the_traits_stage_refuses_a_map_in_another_frame_and_a_bad_centre(tmp_path):
    import pytest

    from experiments.traits import map_ground
    from sapling_jax.io import InputError, write_cloud

    rng = np.random.default_rng(6)
    xy = rng.uniform(-0.8, 0.8, (3000, 2))
    write_cloud(tmp_path / "tls.ply", Cloud(np.c_[xy, _terrain(xy)]))
    terrain = _map(rng)
    write_cloud(tmp_path / "far.ply", Cloud(terrain + [50.0, 0.0, 0.0]))  # beside the cloud: no points under it
    write_cloud(tmp_path / "high.ply", Cloud(terrain + [0.0, 0.0, 2.0]))  # over it, 2 m up: another frame
    with pytest.raises(InputError, match="only 0 map points"):
        map_ground(tmp_path / "tls.ply", tmp_path / "far.ply")
    with pytest.raises(InputError, match=r"\+2\.\d\d m from the cloud's lowest point"):
        map_ground(tmp_path / "tls.ply", tmp_path / "high.ply")
    with pytest.raises(InputError, match="centre_xy must be"):
        map_ground(tmp_path / "tls.ply", tmp_path / "high.ply", [1.0])
