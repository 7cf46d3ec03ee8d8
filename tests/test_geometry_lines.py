"""The point nearest to a bundle of lines against closed forms, and its robust variant against outliers."""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry import nearest_point_to_lines


def test_two_skew_lines_give_the_midpoint_of_their_common_perpendicular():
    # x axis at z = 0 and the y axis shifted to z = 2: the common perpendicular is the z axis, midpoint (0, 0, 1)
    p = nearest_point_to_lines(np.array([[5.0, 0, 0], [0, -3.0, 2.0]]), np.array([[1.0, 0, 0], [0, 2.0, 0]]))
    np.testing.assert_allclose(p, [0.0, 0.0, 1.0], atol=1e-12)


def test_robust_point_ignores_lines_that_miss():
    rng = np.random.default_rng(1)
    target = np.array([1.0, -2.0, 0.5])
    o = rng.normal(0, 3, (40, 3))
    a = target - o + rng.normal(0, 0.002, (40, 3))  # 40 axes through the target
    o_bad = rng.normal(0, 3, (25, 3))
    a_bad = rng.normal(0, 1, (25, 3))  # 25 axes looking anywhere
    origins, dirs = np.r_[o, o_bad], np.r_[a, a_bad]
    plain = nearest_point_to_lines(origins, dirs)
    robust = nearest_point_to_lines(origins, dirs, robust_scale=0.1)
    assert np.linalg.norm(plain - target) > 0.1
    assert np.linalg.norm(robust - target) < 0.01
