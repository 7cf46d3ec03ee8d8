"""Joint coupling: Sim(3) parametrisation, SLAM tie term (vs numpy and finite differences), plug-in, recovery."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from jax.flatten_util import ravel_pytree

from sapling_jax.coupling import (
    CouplingConfig,
    JointCoupling,
    c2f_level_weights,
    pose_lr_schedule,
    robust_kernel,
    sim3_params_matrix,
    sim3_params_zero,
    sim3_split,
    tie_residuals,
)
from sapling_jax.coupling.simulate import noisy_poses, perturb_sim3, random_rotation, random_sim3, sfm_from_truth
from sapling_jax.geometry import se3_exp, se3_inverse, se3_log, sim3_matrix, so3_exp
from sapling_jax.io.cameras import CameraModel
from sapling_jax.io.frames import Frames


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


def dome(n: int = 24, radius: float = 1.2, seed: int = 0) -> np.ndarray:
    """True OpenCV camera poses ``T_M_cam`` on a dome looking at a sapling at (500, 300, 10) (map, far from 0)."""
    rng = np.random.default_rng(seed)
    centre = np.array([500.0, 300.0, 10.0])
    T = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):
        az, el = 2 * np.pi * k / n, np.deg2rad(rng.uniform(10, 45))
        c = centre + radius * np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        z = (centre - c) / np.linalg.norm(centre - c)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        T[k, :3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
        T[k, :3, 3] = c
    return T


def frames_for(T: np.ndarray, offset) -> Frames:
    cam = CameraModel(32, 24, 30.0, 30.0, 16.0, 12.0)
    T = T.copy()
    T[:, :3, 3] -= offset
    return Frames([Path(f"img_{k:03d}.png") for k in range(len(T))], [cam] * len(T), T, offset=offset, frame="M")


def normalised(S: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``N(S z)``: numpy float64 reference for the coupled pose at δ = 0."""
    P = S @ z
    s = np.cbrt(np.linalg.det(S[:3, :3]))
    P[..., :3, :3] /= s
    return P


# --- Sim(3) parametrisation ---------------------------------------------------------------------

@pytest.mark.parametrize("angle", [0.0, 1e-7, 0.5, np.pi - 1e-6, np.pi])
@pytest.mark.parametrize("scale", [1.0, 1.0 + 1e-7, 1.0 - 1e-7, 0.37])
def test_sim3_params_identity_at_zero(x64, angle, scale):
    rng = np.random.default_rng(1)
    axis = rng.normal(size=3)
    R0 = so3_exp(angle * axis / np.linalg.norm(axis))
    S0 = sim3_matrix(scale, R0, rng.normal(size=3))
    s0, R0b, t0 = sim3_split(S0)
    assert s0 == pytest.approx(scale, rel=1e-12)
    S = np.asarray(sim3_params_matrix(sim3_params_zero(jnp.float64), s0, R0b, t0))
    np.testing.assert_allclose(S, S0, atol=1e-12)


@pytest.mark.parametrize("angle", [1e-8, np.pi - 1e-5, np.pi])
def test_sim3_params_gradient_matches_finite_differences(x64, angle):
    """d/dθ of a scalar of ``S(θ)`` at θ = 0 and at a small θ, for ``s0 ≈ 1`` and ``R0`` near/at π."""
    rng = np.random.default_rng(2)
    R0 = so3_exp(angle * np.array([0.0, 0.6, 0.8]))
    s0, t0 = 1.0 + 1e-9, rng.normal(size=3)
    p = rng.normal(size=(5, 3))
    target = rng.normal(size=(5, 3))

    def f(vec):
        th = {"log_s": vec[0], "phi": vec[1:4], "tau": vec[4:7]}
        S = sim3_params_matrix(th, s0, jnp.asarray(R0), jnp.asarray(t0))
        q = p @ S[:3, :3].T + S[:3, 3]
        return jnp.sum((q - target) ** 2)

    for at in (np.zeros(7), 1e-3 * rng.normal(size=7)):
        g = np.asarray(jax.grad(f)(jnp.asarray(at)))
        assert np.all(np.isfinite(g))
        h = 1e-6
        fd = np.array([(f(at + h * e) - f(at - h * e)) / (2 * h) for e in np.eye(7)])
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-7)


def test_sim3_split_rejects_non_similarity():
    with pytest.raises(ValueError):
        sim3_split(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError):
        sim3_split(np.diag([1.0, 2.0, 1.0, 1.0]))


# --- tie term -----------------------------------------------------------------------------------

def test_tie_residuals_match_numpy_se3_log(x64):
    rng = np.random.default_rng(3)
    P = np.stack([se3_exp(np.r_[rng.normal(size=3), rng.normal(size=3) * 0.8]) for _ in range(6)])
    P[0, :3, :3] = so3_exp(np.array([np.pi - 1e-4, 0, 0]))  # a residual rotation near π
    Y = P @ se3_exp(np.concatenate([rng.normal(0, 0.05, (6, 3)), rng.normal(0, 0.05, (6, 3))], 1))
    Y[1] = P[1]  # an exactly zero residual
    Y[0] = P[0] @ se3_exp(np.array([0.1, 0.2, 0.3, 0.0, 0.0, np.pi - 1e-3]))
    ref = se3_log(se3_inverse(P) @ Y)
    r = tie_residuals(jnp.asarray(P[:, :3, :3]), jnp.asarray(P[:, :3, 3]), jnp.asarray(Y[:, :3, :3]),
                      jnp.asarray(Y[:, :3, 3]))
    np.testing.assert_allclose(np.asarray(r), ref, atol=1e-9)
    assert np.abs(np.asarray(r)[1]).max() < 1e-12


@pytest.mark.parametrize("kind", ["l2", "huber", "cauchy"])
def test_robust_kernels(x64, kind):
    c = 2.0
    e = np.array([0.0, 0.5, 1.999, 2.0, 2.001, 5.0, 30.0])
    rho = np.asarray(robust_kernel(jnp.asarray(e**2), kind, c))
    ref = {"l2": e**2, "huber": np.where(e <= c, e**2, 2 * c * e - c**2),
           "cauchy": c**2 * np.log1p(e**2 / c**2)}[kind]
    np.testing.assert_allclose(rho, ref, rtol=1e-12)
    d = jax.vmap(jax.grad(lambda x: robust_kernel(x, kind, c)))(jnp.asarray(e**2))
    assert np.all(np.isfinite(np.asarray(d))) and float(d[0]) == pytest.approx(1.0)  # ρ'(0) = 1: L2 near 0
    if kind != "l2":
        assert rho[-1] < 0.5 * e[-1] ** 2  # outliers down-weighted


def make_coupling(mode="joint", n=24, seed=0, slam_t=0.01, slam_r=0.3, sfm_t=0.0, sfm_r=0.0, dtype=jnp.float32,
                  **cfg):
    rng = np.random.default_rng(seed)
    T_true = dome(n, seed=seed)
    y = noisy_poses(T_true, slam_t, slam_r, rng)
    S_true = random_sim3(rng)
    z = sfm_from_truth(T_true, S_true, sfm_t, sfm_r, rng)
    S0 = perturb_sim3(S_true, T_true[:, :3, 3].mean(0), 0.03, 1.0, rng)
    c = JointCoupling(CouplingConfig(mode=mode, **cfg), y, z, S0, dtype=dtype)
    return c, T_true, S_true, S0, y, z


def test_tie_term_gradient_matches_finite_differences(x64):
    c, T_true, *_ = make_coupling(n=8, sfm_t=0.003, sfm_r=0.2, slam_t=0.02, dtype=jnp.float64, kernel="huber",
                                  kernel_scale=1.5)
    params = c.init(frames_for(T_true, np.array([500.0, 300.0, 10.0])))
    rng = np.random.default_rng(5)
    params = jax.tree_util.tree_map(lambda a: a + 1e-3 * rng.normal(size=a.shape), params)
    flat, unravel = ravel_pytree(params)

    @jax.jit
    def f(v):
        return c.loss(unravel(v), 0)

    g = np.asarray(jax.grad(f)(flat))
    h = 1e-6
    fd = np.array([(f(flat + h * e) - f(flat - h * e)) / (2 * h) for e in np.eye(len(flat))])
    assert np.abs(g).max() > 1e-3  # the check is not on a flat function
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-7 * np.abs(g).max())


# --- the plug-in --------------------------------------------------------------------------------

def test_camera_poses_at_init_are_normalised_S0_z(x64):
    c, T_true, S_true, S0, y, z = make_coupling(dtype=jnp.float64)
    offset = np.array([500.0, 300.0, 10.0])
    params = c.init(frames_for(T_true, offset))
    ref = normalised(S0, z)
    R, t = c.camera_poses(params, jnp.arange(len(z)))
    np.testing.assert_allclose(np.asarray(R), ref[:, :3, :3], atol=1e-10)
    np.testing.assert_allclose(np.asarray(t), ref[:, :3, 3] - offset, atol=1e-9)
    np.testing.assert_allclose(c.T_M_cam(params), ref, atol=1e-9)
    np.testing.assert_allclose(c.S_M_F_learned(params), S0, atol=1e-9)
    np.testing.assert_allclose(c.initial_poses(z), ref, atol=1e-9)
    # S·z with exact SfM poses and S_true gives the true poses
    np.testing.assert_allclose(c.initial_poses(z, S_true), T_true, atol=1e-9)


def test_delta_acts_in_camera_frame_in_metres(x64):
    c, T_true, _, S0, _, z = make_coupling(dtype=jnp.float64)
    params = c.init(frames_for(T_true, np.zeros(3)))
    xi = np.array([0.01, -0.02, 0.03, 0.001, 0.002, -0.003])
    params["delta"] = params["delta"].at[3].set(jnp.asarray(xi))
    np.testing.assert_allclose(c.T_M_cam(params)[3], normalised(S0, z)[3] @ se3_exp(xi), atol=1e-9)


def test_init_selects_rows_by_image_path():
    rng = np.random.default_rng(0)
    T = dome(10)
    names = [Path(f"img_{k:03d}.png") for k in range(10)]
    c = JointCoupling(CouplingConfig(mode="slam_only"), noisy_poses(T, 0.0, 0.0, rng), names=names)
    sub = frames_for(T, np.zeros(3)).subset([7, 2, 5])
    params = c.init(sub)
    assert params["delta"].shape == (3, 6)
    np.testing.assert_allclose(c.T_M_cam(params), T[[7, 2, 5]], atol=1e-4)
    other = frames_for(T, np.zeros(3))
    other.image_paths[0] = Path("elsewhere.png")
    with pytest.raises(ValueError, match="no SfM/SLAM pose"):
        c.init(other)


def test_config_validation():
    with pytest.raises(ValueError, match="mode"):
        CouplingConfig(mode="tight")
    with pytest.raises(ValueError, match="kernel"):
        CouplingConfig(kernel="tukey")
    with pytest.raises(ValueError, match="unknown coupling keys"):
        CouplingConfig.from_dict({"mode": "joint", "lr_S": 1.0})
    with pytest.raises(ValueError, match="needs the SfM poses"):
        JointCoupling(CouplingConfig(mode="joint"), dome(5))


@pytest.mark.parametrize("mode,moves_s,moves_d", [("loose", False, False), ("joint", True, True),
                                                  ("slam_only", False, True)])
def test_optimizer_freezes_what_the_mode_fixes(mode, moves_s, moves_d):
    c, T_true, *_ = make_coupling(mode=mode)
    params = c.init(frames_for(T_true, np.array([500.0, 300.0, 10.0])))
    tx = c.optimizer()
    state = tx.init(params)
    g = jax.tree_util.tree_map(jnp.ones_like, params)
    upd, _ = tx.update(g, state, params)
    assert bool(jnp.any(upd["sim3"]["log_s"] != 0)) == moves_s
    assert bool(jnp.any(upd["delta"] != 0)) == moves_d
    assert float(c.loss(params, 0)) == 0.0 if mode == "loose" else float(c.loss(params, 0)) > 0


def test_tie_alone_recovers_sim3_from_perturbed_init():
    """With only the tie + prior (no images), Adam from a 3 % / 1° wrong ``S0`` recovers the true ``S``
    from 1 cm / 0.3° SLAM noise: the gauge is fixed by SLAM, scale within 0.3 %, centres within 1 cm."""
    c, T_true, S_true, S0, *_ = make_coupling(n=40, seed=4, sfm_t=0.001, sfm_r=0.05, lr_sim3=3e-3,
                                              lr_sim3_final=1e-4, lr_delta=1e-3, lr_delta_final=1e-5,
                                              max_steps=1500)
    params = c.init(frames_for(T_true, np.array([500.0, 300.0, 10.0])))
    tx = c.optimizer()

    @jax.jit
    def step(p, s, k):
        g = jax.grad(c.loss)(p, k)
        u, s = tx.update(g, s, p)
        return optax.apply_updates(p, u), s

    state = tx.init(params)
    s_true = np.cbrt(np.linalg.det(S_true[:3, :3]))
    err0 = abs(np.cbrt(np.linalg.det(S0[:3, :3])) / s_true - 1)
    for k in range(1500):
        params, state = step(params, state, k)
    S = c.S_M_F_learned(params)
    scale_err = abs(np.cbrt(np.linalg.det(S[:3, :3])) / s_true - 1)
    centre_err = np.linalg.norm(c.T_M_cam(params)[:, :3, 3] - T_true[:, :3, 3], axis=1)
    assert err0 == pytest.approx(0.03, rel=1e-6)
    assert scale_err < 0.003, scale_err
    assert centre_err.mean() < 0.01, centre_err.mean()
    R_err = np.rad2deg(np.linalg.norm(se3_log(se3_inverse(S_true) @ S)[3:]))
    assert R_err < 0.2


def test_schedules():
    w = np.stack([np.asarray(c2f_level_weights(s, 100, 8, 0.1, 0.5)) for s in range(0, 101, 5)])
    assert w.shape == (21, 8) and w.min() >= 0 and w.max() <= 1
    assert np.all(np.diff(w, axis=0) >= -1e-7)  # levels only fade in
    assert w[0, 0] == 1 and np.all(w[0, 1:] == 0) and np.all(w[-1] == 1)
    assert np.all(np.asarray(c2f_level_weights(3, 100, 8)) == 1)  # disabled
    sched = pose_lr_schedule(1e-3, 1e-5, 100, delay_frac=0.2)
    assert float(sched(0)) == 0 and float(sched(19)) == 0
    assert float(sched(20)) == pytest.approx(1e-3) and float(sched(100)) == pytest.approx(1e-5, rel=1e-3)


def test_random_rotation_is_a_rotation():
    R = random_rotation(np.random.default_rng(0))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_coarse_to_fine_weights_reach_the_encoding_only_while_poses_are_learned():
    """``level_weights``: None for ``loose`` (and c2f off), BARF weights otherwise; the encoding scales level ``l``'s
    block of the unweighted features by ``w_l`` and the trainer passes them as the field's ``c2f`` variables."""
    from sapling_jax.nerf.hash_encoding import HashGridSpec, encode, init_tables
    from sapling_jax.nerf.poses import FixedPoses, field_variables

    T = dome(6)
    joint = JointCoupling(CouplingConfig(mode="joint", c2f_start_frac=0.1, c2f_end_frac=0.5, max_steps=100), T, T,
                          np.eye(4))
    loose = JointCoupling(CouplingConfig(mode="loose", c2f_start_frac=0.1, c2f_end_frac=0.5, max_steps=100), T, T,
                          np.eye(4))
    assert loose.level_weights(30, 4) is None and FixedPoses().level_weights(30, 4) is None
    # progress 0.3: α = 4·(0.3 − 0.1)/0.4 = 2 → levels 0, 1 on, 2 and 3 off; progress 0.2: α = 1 → level 1 off
    assert np.allclose(joint.level_weights(30, 4), [1, 1, 0, 0])
    assert np.allclose(joint.level_weights(20, 4), [1, 0, 0, 0])
    assert np.allclose(joint.level_weights(25, 4), [1, 0.5, 0, 0], atol=1e-6)
    spec = HashGridSpec(4, 2, 10, 4, 32)
    tables = init_tables(jax.random.PRNGKey(0), spec, scale=1.0)
    x = jax.random.uniform(jax.random.PRNGKey(1), (7, 3))
    w = jnp.array([1.0, 0.5, 0.25, 0.0])
    assert np.allclose(encode(tables, x, spec, w), encode(tables, x, spec) * np.repeat(w, 2), atol=1e-6)
    params = {"params": {"a": 1}}
    assert field_variables(params, loose, 30, 4) is params
    fv = field_variables(params, joint, 30, 4)
    assert fv["params"] is params["params"] and np.allclose(fv["c2f"]["level_weights"], [1, 1, 0, 0])
