"""JAX Lie groups: agree with the numpy (float64) versions, gradients are finite and correct, float32 near identity."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from sapling_jax.geometry import lie_jax as lj
from sapling_jax.geometry import se3_exp, se3_log, sim3_exp, sim3_log, so3_exp, so3_log

RNG = np.random.default_rng(11)


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


def _rotvecs(theta):
    axis = RNG.normal(size=(40, 3))
    return theta * axis / np.linalg.norm(axis, axis=1, keepdims=True)


def _tangents(dim, theta):
    """(40, dim) twists (dim 6) or Sim(3) tangents (dim 7) with rotation angle ``theta``."""
    xi = RNG.normal(size=(40, dim))
    xi[:, 3:6] = _rotvecs(theta)
    return xi


# θ on both sides of the series switch (θ² = 1e-2), at zero, and near π
THETAS = [0.0, 1e-9, 1e-4, 0.09, 0.11, 1.0, 3.0, np.pi - 1e-7]


@jax.jit
def _all_jax(w, xi6, xi7, R, T, S):
    return (lj.so3_exp(w), lj.so3_log(R), lj.se3_exp(xi6), lj.se3_log(T), lj.sim3_exp(xi7), lj.sim3_log(S))


def test_matches_numpy_float64(x64):
    """Every θ regime in one batch (one compilation): exp equal to numpy, log inverts exp and equals numpy."""
    w = np.concatenate([_rotvecs(th) for th in THETAS])
    xi6 = np.concatenate([_tangents(6, th) for th in THETAS])
    xi7 = np.concatenate([_tangents(7, th) for th in THETAS])
    xi7[:, 6] = RNG.uniform(-3, 3, size=len(xi7))
    xi7[:5, 6] = [0.0, 1e-9, 1e-3, 1.999, 2.001]  # the moment series / recurrence switch at |σ| = 2
    R, T, S = so3_exp(w), se3_exp(xi6), sim3_exp(xi7)
    R_j, w_j, T_j, xi6_j, S_j, xi7_j = (np.asarray(a) for a in _all_jax(w, xi6, xi7, R, T, S))
    np.testing.assert_allclose(R_j, R, atol=1e-14)
    np.testing.assert_allclose(T_j, T, atol=1e-13)
    np.testing.assert_allclose(S_j, S, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(so3_exp(w_j), R, atol=1e-13)
    np.testing.assert_allclose(se3_exp(xi6_j), T, atol=1e-12)
    np.testing.assert_allclose(sim3_exp(xi7_j), S, rtol=1e-11, atol=1e-11)
    below_pi = np.linalg.norm(w, axis=1) < 3.1  # the log is unique there: compare it directly
    np.testing.assert_allclose(w_j[below_pi], so3_log(R)[below_pi], atol=1e-13)
    np.testing.assert_allclose(xi6_j[below_pi], se3_log(T)[below_pi], atol=1e-12)
    np.testing.assert_allclose(xi7_j[below_pi], sim3_log(S)[below_pi], atol=1e-10)


def test_vmap_and_batch_shapes(x64):
    xi = RNG.normal(size=(2, 5, 6)) * 0.5
    np.testing.assert_allclose(jax.jit(jax.vmap(lj.se3_exp))(xi[0]), se3_exp(xi[0]), atol=1e-13)
    assert jax.eval_shape(lj.se3_exp, xi).shape == (2, 5, 4, 4)
    assert jax.eval_shape(lj.sim3_log, jnp.zeros((3, 4, 4))).shape == (3, 7)


def _grad_points(n):
    """Exactly zero, tiny, just either side of the series switch, and generic tangents."""
    d = RNG.normal(size=n)
    d /= np.linalg.norm(d)
    return jnp.asarray(np.stack([0 * d, 1e-5 * d, 0.099 * d, 0.101 * d, 0.7 * RNG.normal(size=n)]))


@pytest.mark.parametrize("name", ["so3_exp", "so3_log", "se3_exp", "se3_log", "sim3_exp", "sim3_log"])
def test_check_grads_including_exact_zero(x64, name):
    """``jax.test_util.check_grads`` (reverse mode, plus forward for the exps of SO(3)/SE(3)) against
    finite differences on batches that include 0; a NaN anywhere fails the comparison."""
    f = getattr(lj, name)
    n = {"so3": 3, "se3": 6, "sim3": 7}[name.split("_")[0]]
    x = _grad_points(n)
    if name.endswith("log"):  # differentiate the log at group elements near the same points
        x = getattr(lj, name.replace("log", "exp"))(x)
    modes = ("fwd", "rev") if name in ("so3_exp", "se3_exp") else ("rev",)  # fwd of the rest: compile time
    check_grads(jax.jit(jax.vmap(f)), (x,), order=1, modes=modes, atol=1e-6, rtol=1e-6)


def test_float32_gradients_finite_at_exact_identity():
    """float32 Jacobians at the identity are finite, and d log/dT · d exp/dxi = I (log∘exp has gradient I)."""
    J_exp = jax.jit(jax.jacrev(lj.se3_exp))(jnp.zeros(6, jnp.float32))
    J_log = jax.jit(jax.jacrev(lj.se3_log))(jnp.eye(4, dtype=jnp.float32))
    J_sim3 = jax.jit(jax.jacrev(lj.sim3_exp))(jnp.zeros(7, jnp.float32))
    assert J_exp.dtype == J_log.dtype == J_sim3.dtype == jnp.float32
    for J in (J_exp, J_log, J_sim3):
        assert bool(jnp.all(jnp.isfinite(J)))
    np.testing.assert_allclose(jnp.einsum("iab,abj->ij", J_log, J_exp), np.eye(6), atol=1e-6)
    # d exp(xi)/d sigma at 0 is diag(1, 1, 1, 0): the scale generator
    np.testing.assert_allclose(J_sim3[..., 6], np.diag([1.0, 1, 1, 0]), atol=1e-7)


@jax.jit
def _f32_cases(xi, T, w):
    return lj.sim3_exp(xi), lj.se3_log(T), lj.so3_log(lj.so3_exp(w))


def test_float32_accurate_near_identity():
    """float32 results stay within a few ulps of float64 truth (no 1 − cos θ cancellation)."""
    scales = np.repeat([1e-7, 1e-5, 1e-3, 1e-1], 50)[:, None]
    xi = (RNG.normal(size=(200, 7)) * scales).astype(np.float32)
    T32 = se3_exp(xi[:, :6].astype(np.float64)).astype(np.float32)
    S32, log32, w_back = (np.asarray(a) for a in _f32_cases(xi, T32, xi[:, 3:6]))
    assert S32.dtype == np.float32
    np.testing.assert_allclose(S32, sim3_exp(xi.astype(np.float64)), rtol=0, atol=3e-7)  # ≈ 2.5 ulps at 1
    # log of a float32 matrix vs the float64 log of the very same matrix
    np.testing.assert_allclose(log32, se3_log(T32.astype(np.float64)), rtol=0, atol=3e-7)
    # tiny rotations keep their relative precision through exp and log (a trace formula would give 0)
    np.testing.assert_allclose(w_back, xi[:, 3:6], rtol=1e-5, atol=0)
