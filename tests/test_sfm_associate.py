"""SLAM camera poses between 1 Hz poses of a walk around a dome, against the analytic circle."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sapling_jax.geometry import make_T, umeyama
from sapling_jax.io.trajectory import Trajectory
from sapling_jax.sfm import slam_camera_poses
from sapling_jax.sfm.associate import hermite_positions

R_M, OMEGA = 1.2, 0.35  # dome radius (m) and angular rate (rad/s): the plot preset's walk, θ = 0.35 rad per pose


def _circle(t_s: np.ndarray) -> np.ndarray:
    """T_M_base on the circle, facing the centre (x forward), 1.0 m up."""
    a = OMEGA * t_s
    p = np.stack([R_M * np.cos(a), R_M * np.sin(a), np.ones_like(a)], 1)
    return make_T(Rotation.from_euler("z", (a + np.pi)[:, None]).as_matrix(), p)


def _walk():
    t_s = np.arange(0.0, 18.01, 1.0)
    traj = Trajectory(np.round(t_s * 1e9).astype(np.int64), _circle(t_s), frame="M")
    q_s = np.arange(1.05, 17.0, 0.37)  # image stamps between the poses
    return traj, q_s, _circle(q_s)


def test_cubic_removes_the_chord_shrink_of_a_circled_dome():
    traj, q_s, truth = _walk()
    q = np.round(q_s * 1e9).astype(np.int64)
    T_base_cam = make_T(Rotation.from_euler("xyz", [-90, 0, -90], degrees=True).as_matrix(), [0.12, 0.0, 0.06])
    errs, scales = {}, {}
    for how in ("linear", "cubic"):
        T, valid = slam_camera_poses(traj, T_base_cam, q, interpolation=how)
        assert valid.all()
        c_true = (truth @ T_base_cam)[:, :3, 3]
        errs[how] = np.linalg.norm(T[:, :3, 3] - c_true, axis=1)
        scales[how] = umeyama(c_true, T[:, :3, 3])[2]
    # the chord's sag r(1 − cos θ/2) bounds the linear error; its mean inward pull ≈ θ²/12 of the radius
    theta = OMEGA * 1.0
    assert errs["linear"].max() == pytest.approx(R_M * (1 - np.cos(theta / 2)), rel=0.15)
    assert scales["linear"] - 1 == pytest.approx(-(theta**2) / 12, rel=0.3)
    # the cubic's error is fourth order: > 20x smaller, scale within 0.05 %
    assert errs["cubic"].max() < errs["linear"].max() / 20
    assert abs(scales["cubic"] - 1) < 5e-4


def test_hermite_is_exact_on_poses_and_for_uniform_motion_and_stops_at_gaps():
    t_ns = np.array([0, 1, 2, 5, 6], dtype=np.int64) * 1_000_000_000
    p = np.stack([np.array([0.0, 1, 2, 5, 6]), np.zeros(5), np.zeros(5)], 1)  # 1 m/s along x, 3 s outage
    np.testing.assert_allclose(hermite_positions(t_ns, p, t_ns), p, atol=1e-12)
    q = np.array([500_000_000, 1_700_000_000, 5_250_000_000])
    np.testing.assert_allclose(hermite_positions(t_ns, p, q, max_gap_ns=1_500_000_000)[:, 0], [0.5, 1.7, 5.25],
                               atol=1e-12)
    # a parabola y = t² sampled at 1 Hz: central differences give the true velocity at inner poses, so the
    # Hermite cubic reproduces the parabola exactly on inner intervals
    t = np.arange(0, 6, dtype=np.int64) * 1_000_000_000
    pp = np.stack([np.zeros(6), (t * 1e-9) ** 2, np.zeros(6)], 1)
    qq = np.array([1_300_000_000, 2_500_000_000, 3_900_000_000])
    np.testing.assert_allclose(hermite_positions(t, pp, qq)[:, 1], (qq * 1e-9) ** 2, atol=1e-12)


def test_unknown_interpolation_is_refused():
    traj, q_s, _ = _walk()
    with pytest.raises(ValueError, match="interpolation"):
        slam_camera_poses(traj, np.eye(4), np.array([1], dtype=np.int64), interpolation="spline")
