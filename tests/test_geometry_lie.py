"""numpy SO(3)/SE(3)/Sim(3) and quaternions against scipy (Rotation, expm/logm) and analytic answers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from sapling_jax.geometry import (
    R_to_quat_wxyz,
    R_to_quat_xyzw,
    hat,
    make_T,
    quat_canonical_xyzw,
    quat_multiply_xyzw,
    quat_normalize,
    quat_wxyz_to_R,
    quat_xyzw_to_R,
    se3_adjoint,
    se3_exp,
    se3_hat,
    se3_inverse,
    se3_log,
    se3_transform_points,
    sim3_adjoint,
    sim3_decompose,
    sim3_exp,
    sim3_inverse,
    sim3_log,
    sim3_matrix,
    so3_angle,
    so3_exp,
    so3_left_jacobian,
    so3_left_jacobian_inv,
    so3_log,
    so3_project,
    vee,
)

RNG = np.random.default_rng(7)
vec3 = arrays(np.float64, 3, elements=st.floats(-10, 10, allow_nan=False))
unit_axis = vec3.filter(lambda v: np.linalg.norm(v) > 1e-3).map(lambda v: v / np.linalg.norm(v))
# angles spanning the Taylor branch, the closed form and the near-π region
angles = st.one_of(st.floats(0, 1e-6), st.floats(1e-6, 0.1), st.floats(0.1, np.pi - 1e-3),
                   st.floats(np.pi - 1e-3, np.pi))


def sim3_hat(xi):
    X = np.zeros((4, 4))
    X[:3, :3] = hat(xi[3:6]) + xi[6] * np.eye(3)
    X[:3, 3] = xi[:3]
    return X


def test_hat_vee_cross_product():
    a, b = RNG.normal(size=(2, 5, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", hat(a), b), np.cross(a, b), atol=1e-14)
    np.testing.assert_allclose(vee(hat(a)), a, atol=0)


def test_so3_exp_matches_scipy_batched():
    w = RNG.normal(size=(4, 50, 3))
    ref = Rotation.from_rotvec(w.reshape(-1, 3)).as_matrix().reshape(4, 50, 3, 3)
    np.testing.assert_allclose(so3_exp(w), ref, atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(axis=unit_axis, theta=angles)
def test_so3_log_round_trip_all_angles(axis, theta):
    R = Rotation.from_rotvec(axis * theta).as_matrix()
    w = so3_log(R)
    assert np.linalg.norm(w) <= np.pi + 1e-12
    np.testing.assert_allclose(so3_exp(w), R, atol=1e-13)
    np.testing.assert_allclose(np.linalg.norm(w), theta, atol=1e-12)
    if theta < np.pi - 1e-6:  # away from π the axis is unique, not only up to sign
        np.testing.assert_allclose(w, axis * theta, atol=1e-12)


def test_so3_log_exactly_pi_and_identity():
    for axis in np.eye(3):
        R = Rotation.from_rotvec(np.pi * axis).as_matrix()
        np.testing.assert_allclose(np.abs(so3_log(R)), np.pi * axis, atol=1e-15)
    np.testing.assert_array_equal(so3_log(np.eye(3)), np.zeros(3))
    # tiny angle: relative accuracy, where the trace formula would return 0
    w = np.array([1e-10, -2e-10, 3e-10])
    np.testing.assert_allclose(so3_log(so3_exp(w)), w, rtol=1e-12)


def test_so3_angle_matches_scipy():
    R = Rotation.random(100, random_state=1)
    np.testing.assert_allclose(so3_angle(R.as_matrix()), R.magnitude(), atol=1e-13)


def test_left_jacobian_is_integral_and_inverse():
    w = RNG.normal(size=(20, 3))
    J = so3_left_jacobian(w)
    # J_l(w) = Σ (w^)^k/(k+1)!  equals the (0:3, 3) block of expm([[w^, I], [0, 0]]) in 6×6 form
    for k in range(5):
        M = np.zeros((6, 6))
        M[:3, :3] = hat(w[k])
        M[:3, 3:] = np.eye(3)
        np.testing.assert_allclose(J[k], expm(M)[:3, 3:], atol=1e-13)
    np.testing.assert_allclose(J @ so3_left_jacobian_inv(w), np.broadcast_to(np.eye(3), J.shape), atol=1e-12)
    small = np.array([[1e-5, 0, 0], [0, 0, 0]])
    np.testing.assert_allclose(so3_left_jacobian(small) @ so3_left_jacobian_inv(small),
                               np.broadcast_to(np.eye(3), (2, 3, 3)), atol=1e-15)


def test_so3_project():
    R = Rotation.random(10, random_state=2).as_matrix()
    noisy = R + 1e-4 * RNG.normal(size=R.shape)
    P = so3_project(noisy)
    np.testing.assert_allclose(P @ np.swapaxes(P, -1, -2), np.broadcast_to(np.eye(3), P.shape), atol=1e-14)
    assert np.all(np.linalg.det(P) > 0)
    np.testing.assert_allclose(P, R, atol=1e-3)
    reflected = R * np.array([1, 1, -1])  # det −1 input still gives a rotation
    assert np.all(np.linalg.det(so3_project(reflected)) > 0)


# ---- quaternions -----------------------------------------------------------------------------------


def test_quaternion_orders_match_scipy():
    rot = Rotation.random(200, random_state=3)
    q_xyzw = rot.as_quat()  # scipy is x y z w
    np.testing.assert_allclose(quat_xyzw_to_R(q_xyzw), rot.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(quat_wxyz_to_R(q_xyzw[:, [3, 0, 1, 2]]), rot.as_matrix(), atol=1e-14)
    canon = q_xyzw * np.where(q_xyzw[:, 3:] < 0, -1, 1)
    np.testing.assert_allclose(R_to_quat_xyzw(rot.as_matrix()), canon, atol=1e-14)
    np.testing.assert_allclose(R_to_quat_wxyz(rot.as_matrix()), canon[:, [3, 0, 1, 2]], atol=1e-14)


def test_quaternion_known_values_and_pi():
    # 90° about z: q = (0, 0, sin 45°, cos 45°)
    R = quat_xyzw_to_R([0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    # 180° rotations: w = 0, every Shepperd pivot exercised; canonical first non-zero component positive
    for axis in [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -1, 1]]:
        axis = np.array(axis, float)
        R = 2 * np.outer(axis, axis) / (axis @ axis) - np.eye(3)  # exact: entries are 0 and ±1
        q = R_to_quat_xyzw(R)
        axis /= np.linalg.norm(axis)
        expected = np.r_[axis, 0.0] * (1 if axis[np.flatnonzero(axis)[0]] > 0 else -1)
        np.testing.assert_allclose(q, expected, atol=1e-15)
    # just short of π the sign follows w > 0
    R = Rotation.from_rotvec((np.pi - 1e-9) * np.array([0, 0, -1.0])).as_matrix()
    np.testing.assert_allclose(R_to_quat_xyzw(R), [0, 0, -1, np.sin(0.5e-9)], atol=1e-15)
    # unnormalised input is normalised
    np.testing.assert_allclose(quat_xyzw_to_R([0, 0, 0, 5.0]), np.eye(3))
    with pytest.raises(ValueError, match="zero"):
        quat_normalize([0, 0, 0, 0])


def test_quaternion_canonical_and_product():
    q = quat_canonical_xyzw(-Rotation.random(50, random_state=4).as_quat())
    assert np.all(q[:, 3] >= 0)
    a, b = Rotation.random(2, random_state=5)
    np.testing.assert_allclose(quat_xyzw_to_R(quat_multiply_xyzw(a.as_quat(), b.as_quat())),
                               (a * b).as_matrix(), atol=1e-14)


# ---- SE(3) -------------------------------------------------------------------------------------------


def test_se3_exp_matches_expm_and_log_inverts():
    xi = RNG.normal(size=(30, 6))
    xi[:, 3:] *= 0.5  # |phi| < π so the log is the inverse
    T = se3_exp(xi)
    for k in range(5):
        np.testing.assert_allclose(T[k], expm(se3_hat(xi[k])), atol=1e-13)
    np.testing.assert_allclose(se3_log(T), xi, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(rho=vec3, axis=unit_axis, theta=angles)
def test_se3_round_trip_property(rho, axis, theta):
    T = make_T(Rotation.from_rotvec(axis * theta).as_matrix(), rho)
    np.testing.assert_allclose(se3_exp(se3_log(T)), T, atol=1e-11)


def test_se3_inverse_compose_adjoint():
    T = se3_exp(RNG.normal(size=(10, 6)))
    np.testing.assert_allclose(se3_inverse(T), np.linalg.inv(T), atol=1e-13)
    np.testing.assert_allclose(T @ se3_inverse(T), np.broadcast_to(np.eye(4), T.shape), atol=1e-13)
    xi = 0.3 * RNG.normal(size=(10, 6))
    lhs = se3_log(T @ se3_exp(xi) @ se3_inverse(T))
    np.testing.assert_allclose(lhs, np.einsum("nij,nj->ni", se3_adjoint(T), xi), atol=1e-12)
    p = RNG.normal(size=(10, 7, 3))
    ph = np.concatenate([p, np.ones((10, 7, 1))], -1)
    np.testing.assert_allclose(se3_transform_points(T, p), np.einsum("nij,nkj->nki", T, ph)[..., :3], atol=1e-13)


# ---- Sim(3) ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("sigma", [0.0, 1e-9, 1e-4, 0.3, -1.5, 1.99, 2.01, 4.0])
@pytest.mark.parametrize("theta", [0.0, 1e-9, 1e-4, 1e-3, 0.5, 3.0])
def test_sim3_exp_matches_expm(sigma, theta):
    axis = np.array([0.2, -0.5, 0.84])
    axis /= np.linalg.norm(axis)
    xi = np.r_[0.7, -1.1, 0.4, theta * axis, sigma]
    S = sim3_exp(xi)
    np.testing.assert_allclose(S, expm(sim3_hat(xi)), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(sim3_log(S), xi, atol=1e-11)


@settings(max_examples=50, deadline=None)
@given(rho=vec3, axis=unit_axis, theta=angles, log_s=st.floats(-3, 3))
def test_sim3_round_trip_property(rho, axis, theta, log_s):
    S = sim3_matrix(np.exp(log_s), Rotation.from_rotvec(axis * theta).as_matrix(), rho)
    np.testing.assert_allclose(sim3_exp(sim3_log(S)), S, rtol=1e-10, atol=1e-10)


def test_sim3_decompose_inverse_adjoint():
    xi = RNG.normal(size=(10, 7)) * np.r_[1, 1, 1, 0.5, 0.5, 0.5, 0.5]
    S = sim3_exp(xi)
    s, R, t = sim3_decompose(S)
    np.testing.assert_allclose(s, np.exp(xi[:, 6]), rtol=1e-13)
    np.testing.assert_allclose(sim3_matrix(s, R, t), S, atol=1e-14)
    np.testing.assert_allclose(sim3_inverse(S), np.linalg.inv(S), atol=1e-12)
    d = 0.2 * RNG.normal(size=(10, 7))
    lhs = sim3_log(S @ sim3_exp(d) @ sim3_inverse(S))
    np.testing.assert_allclose(lhs, np.einsum("nij,nj->ni", sim3_adjoint(S), d), atol=1e-11)
    with pytest.raises(ValueError, match="Sim"):
        sim3_decompose(np.diag([1.0, 1.0, -1.0, 1.0]))
