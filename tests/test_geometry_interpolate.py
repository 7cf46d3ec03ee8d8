"""Pose interpolation: endpoints, analytic constant-rate motion, scipy Slerp, gap mask, ns precision."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from sapling_jax.geometry import interpolate_poses, make_T, so3_exp

T0_NS = 1_700_000_000_123_456_789  # a realistic epoch stamp: float64 seconds could not hold it to 1 ns


def _random_traj(n, seed):
    rng = np.random.default_rng(seed)
    t = T0_NS + np.cumsum(rng.integers(1, 200_000_000, size=n))
    T = make_T(Rotation.random(n, random_state=seed).as_matrix(), rng.normal(size=(n, 3)) * 10)
    return t, T


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 12))
def test_queries_on_stamps_return_the_poses_exactly(seed, n):
    t, T = _random_traj(n, seed)
    Tq, valid = interpolate_poses(t, T, t)
    assert valid.all()
    np.testing.assert_array_equal(Tq, T)


def test_constant_rate_rotation_and_translation_are_recovered():
    # yaw rate 0.3 rad/s, velocity (1, 2, 0) m/s, 1 s apart: at α the yaw is 0.3α and p = α·v exactly
    t = np.array([T0_NS, T0_NS + 1_000_000_000])
    T = make_T(so3_exp(np.array([[0, 0, 0], [0, 0, 0.3]])), [[0, 0, 0], [1, 2, 0]])
    q = T0_NS + np.array([1, 250_000_000, 500_000_000, 999_999_999])
    Tq, valid = interpolate_poses(t, T, q)
    assert valid.all()
    alpha = (q - T0_NS) / 1e9
    np.testing.assert_allclose(Tq[:, :3, :3], so3_exp(np.outer(alpha, [0, 0, 0.3])), atol=1e-15)
    np.testing.assert_allclose(Tq[:, :3, 3], np.outer(alpha, [1, 2, 0]), atol=1e-15)
    # 1 ns after the first stamp is distinguishable (int64 arithmetic, no float-second round-off)
    assert Tq[0, 0, 3] == pytest.approx(1e-9, rel=1e-6)


def test_matches_scipy_slerp_and_takes_the_short_way():
    t, T = _random_traj(20, 5)
    rng = np.random.default_rng(0)
    q = np.sort(rng.integers(t[0], t[-1], size=200))
    Tq, valid = interpolate_poses(t, T, q)
    assert valid.all()
    ts = (t - t[0]).astype(float)
    slerp = Slerp(ts, Rotation.from_matrix(T[:, :3, :3]))
    np.testing.assert_allclose(Tq[:, :3, :3], slerp((q - t[0]).astype(float)).as_matrix(), atol=1e-9)
    for k in range(3):
        np.testing.assert_allclose(Tq[:, k, 3], np.interp(q - t[0], ts, T[:, k, 3]), atol=1e-9)


def test_validity_mask_out_of_range_and_gaps():
    t = T0_NS + np.array([0, 100, 200, 10_000, 10_100])
    T = make_T(np.broadcast_to(np.eye(3), (5, 3, 3)), np.arange(15.0).reshape(5, 3))
    q = T0_NS + np.array([-1, 0, 50, 5_000, 10_000, 10_050, 10_100, 10_101])
    Tq, valid = interpolate_poses(t, T, q, max_gap_ns=500)
    np.testing.assert_array_equal(valid, [False, True, True, False, True, True, True, False])
    assert np.isnan(Tq[~valid]).all()
    np.testing.assert_allclose(Tq[2, :3, 3], [1.5, 2.5, 3.5])
    # without max_gap the query in the long gap is interpolated
    _, valid_all = interpolate_poses(t, T, q)
    np.testing.assert_array_equal(valid_all, [False, True, True, True, True, True, True, False])


def test_bad_inputs():
    t, T = _random_traj(3, 1)
    with pytest.raises(ValueError, match="increasing"):
        interpolate_poses(t[::-1], T, t)
    with pytest.raises(ValueError, match="stamps but"):
        interpolate_poses(t[:2], T, t)
    with pytest.raises(ValueError, match="empty"):
        interpolate_poses(t[:0], T[:0], t)
