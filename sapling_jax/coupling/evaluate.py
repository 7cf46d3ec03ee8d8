"""Fair evaluation of a coupling: test poses refined with the field frozen, pose errors vs truth.

Refining training poses lowers held-out PSNR unless the test views' poses get the same chance, so
every method's test views start from its own estimate (``N(S·z_k)`` for SfM-based couplings, the SLAM
pose for ``slam_only``) and get the same budget: ``steps`` Adam steps on per-view corrections
``T_k·exp(ξ_k)`` minimising the photometric L2 of ``n_rays`` random pixels, the radiance field, the
occupancy grid and the mean appearance embedding frozen (BARF evaluates the same way, 100 steps).

Pose errors are given in the map frame as estimated (absolute: the map is metric and fixed by SLAM)
and after a Sim(3) Umeyama alignment of the camera centres to truth (the usual BARF/CamP protocol).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sapling_jax.geometry import se3_inverse, se3_log, sim3_decompose, umeyama
from sapling_jax.geometry.lie_jax import se3_exp
from sapling_jax.nerf.rays import rays_from_poses
from sapling_jax.nerf.renderer import render_rays


def refine_poses_frozen(result, T_local: np.ndarray, d_cam: list[np.ndarray], rgb: list[np.ndarray],
                        steps: int = 100, lr: float = 1e-3, lr_final: float = 1e-4, n_rays: int = 512,
                        seed: int = 0) -> np.ndarray:
    """Refined ``T_local (M, 4, 4)`` of M test views given their pixels' camera-frame directions
    ``d_cam[k] (P_k, 3)`` and colours ``rgb[k] (P_k, 3)``; ``result`` is the trainer's ``TrainResult``.
    ``steps = 0`` returns the poses unchanged."""
    T_local = np.asarray(T_local, np.float64)
    if steps <= 0:
        return T_local.copy()
    cam = np.concatenate([np.full(len(d), k, np.int32) for k, d in enumerate(d_cam)])
    d_all = jnp.asarray(np.concatenate(d_cam).astype(np.float32))
    rgb_all = jnp.asarray(np.concatenate(rgb).astype(np.float32))
    cam_all = jnp.asarray(cam)
    R0 = jnp.asarray(T_local[:, :3, :3], jnp.float32)
    t0 = jnp.asarray(T_local[:, :3, 3], jnp.float32)
    spec = result.scene.render
    model, field, grid = result.model, result.params, result.grid
    tx = optax.adam(optax.exponential_decay(lr, steps, lr_final / lr))

    def loss_fn(xi, key):
        k_idx, k_march = jax.random.split(key)
        idx = jax.random.randint(k_idx, (n_rays,), 0, d_all.shape[0])
        c = cam_all[idx]
        D = se3_exp(xi)[c]
        R = R0[c] @ D[:, :3, :3]
        t = jnp.einsum("bij,bj->bi", R0[c], D[:, :3, 3]) + t0[c]
        o, d = rays_from_poses(R, t, d_all[idx])
        out = render_rays(model, field, o, d, jnp.full((n_rays,), -1, jnp.int32), grid, spec, key=k_march)
        m = out["ray_complete"].astype(jnp.float32)
        se = jnp.sum((out["rgb"] - rgb_all[idx]) ** 2, axis=-1)
        return jnp.sum(se * m) / jnp.maximum(jnp.sum(m), 1.0)

    @partial(jax.jit, donate_argnums=(0, 1))
    def step(xi, state, key):
        g = jax.grad(loss_fn)(xi, key)
        upd, state = tx.update(g, state, xi)
        return optax.apply_updates(xi, upd), state

    xi = jnp.zeros((len(T_local), 6), jnp.float32)
    state = tx.init(xi)
    key = jax.random.PRNGKey(seed)
    for k in range(steps):
        xi, state = step(xi, state, jax.random.fold_in(key, k))
    D = np.asarray(se3_exp(jnp.asarray(xi, jnp.float32)), np.float64)
    return T_local @ D


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """Angle of rotations ``(…, 3, 3)`` in degrees (stable near 0 and π)."""
    c = (np.trace(R, axis1=-2, axis2=-1) - 1) / 2
    s = np.linalg.norm(np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                                 R[..., 1, 0] - R[..., 0, 1]], -1), axis=-1) / 2
    return np.rad2deg(np.arctan2(s, c))


def pose_errors(T_est: np.ndarray, T_true: np.ndarray) -> dict:
    """Camera pose errors of ``T_est`` vs ``T_true`` (N, 4, 4), same frame.

    ``centre_*_m``/``rot_*_deg``: as estimated; ``aligned_centre_rmse_m``/``aligned_rot_mean_deg``
    after the Umeyama Sim(3) ``T_true ≈ S·T_est`` of the centres; ``align_scale`` its scale."""
    T_est, T_true = np.asarray(T_est, np.float64), np.asarray(T_true, np.float64)
    c_err = np.linalg.norm(T_est[:, :3, 3] - T_true[:, :3, 3], axis=1)
    r_err = rotation_angle_deg(np.swapaxes(T_est[:, :3, :3], 1, 2) @ T_true[:, :3, :3])
    R, t, s = umeyama(T_est[:, :3, 3], T_true[:, :3, 3], with_scale=True)
    c_al = s * T_est[:, :3, 3] @ R.T + t
    r_al = rotation_angle_deg(np.swapaxes(R @ T_est[:, :3, :3], 1, 2) @ T_true[:, :3, :3])
    return {"centre_mean_m": float(c_err.mean()), "centre_max_m": float(c_err.max()),
            "centre_rmse_m": float(np.sqrt(np.mean(c_err**2))), "rot_mean_deg": float(r_err.mean()),
            "aligned_centre_rmse_m": float(np.sqrt(np.mean(np.sum((c_al - T_true[:, :3, 3]) ** 2, axis=1)))),
            "aligned_rot_mean_deg": float(r_al.mean()), "align_scale": float(s)}


def sim3_errors(S_est: np.ndarray, S_true: np.ndarray) -> dict:
    """``scale_err`` = ``s_est/s_true − 1``, ``rot_err_deg`` of ``R_trueᵀ R_est``, ``trans_err_m`` of
    ``S_true⁻¹·S_est`` mapped to the map scale (translation of the relative similarity × ``s_true``)."""
    s_e, R_e, _ = sim3_decompose(S_est)
    s_t, R_t, _ = sim3_decompose(S_true)
    rel = np.linalg.inv(S_true) @ S_est
    return {"scale_err": float(s_e / s_t - 1.0), "rot_err_deg": float(rotation_angle_deg(R_t.T @ R_e)),
            "trans_err_m": float(np.linalg.norm(rel[:3, 3]) * s_t)}


def registration_cloud_metrics(T_est: np.ndarray, T_true: np.ndarray, ref_xyz: np.ndarray,
                               thresholds=(0.01, 0.02, 0.05)) -> dict:
    """What the cameras' frame error alone does to a reconstruction: the Sim(3) ``A`` with
    ``c_est ≈ A·c_true`` (Umeyama of the camera centres) applied to the true surface sample, scored
    against it (:func:`compare_clouds`). A NeRF is built in its cameras' frame, so a perfect field
    trained on ``T_est`` lands at ``A·truth``; this isolates the coupling from the field's quality."""
    from sapling_jax.eval.cloud_metrics import compare_clouds

    R, t, s = umeyama(np.asarray(T_true)[:, :3, 3], np.asarray(T_est)[:, :3, 3], with_scale=True)
    moved = s * np.asarray(ref_xyz, np.float64) @ R.T + t
    return compare_clouds(moved, ref_xyz, thresholds)


def relative_twist(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """``log(T_a^{-1} T_b)`` (N, 6): the per-frame residual between two pose sets (host, float64)."""
    return se3_log(se3_inverse(T_a) @ T_b)
