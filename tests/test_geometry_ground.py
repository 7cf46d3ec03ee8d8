"""The LiDAR map's ground grid against an analytic terrain, and the export's below-ground crop."""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry import ground_grid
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
