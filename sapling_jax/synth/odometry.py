"""The "SLAM output": the true trajectory with drift and noise, expressed in the session's own map frame.

Map frame: VILENS starts its map at the first pose, gravity-aligned (the IMU fixes roll and pitch), so
``T_M_W`` is the inverse of the first true base pose with its roll and pitch removed — each session
thus has its own random SE(3) (yaw + translation) offset from W.

Drift: each true relative motion ``ΔT_i = T_{i-1}⁻¹ T_i`` over path length ``d_i`` (m) is perturbed,
``ΔT̃_i = ΔT_i · Exp(ξ_i)``, ``ξ_i = b·d_i + σ·√d_i·n_i`` with twist ``ξ = (ρ, φ)``: a per-session
bias ``b`` (scale error along x ``scale_error``, yaw rate ``yaw_bias_deg_per_m``, small roll/pitch
biases) plus random walk ``σ = (σ_t, σ_t, σ_t, σ_r, σ_r, σ_r)``; the drifted poses are the composition
``T̃_i = T̃_{i-1} ΔT̃_i``. On top, each written pose gets white noise ``Exp(η)`` (``pose_sigma_t_m``,
``pose_sigma_r_deg``) that does not accumulate (the jitter of the estimator).
"""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry import se3_exp, se3_inverse, so3_log


def gravity_aligned_inverse(T_W_b0: np.ndarray) -> np.ndarray:
    """``T_M_W`` of a map whose origin is the pose ``T_W_b0`` with roll and pitch removed (yaw kept)."""
    fwd = T_W_b0[:3, 0].copy()
    yaw = np.arctan2(fwd[1], fwd[0])
    c, s = np.cos(yaw), np.sin(yaw)
    T_W_M = np.eye(4)
    T_W_M[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T_W_M[:3, 3] = T_W_b0[:3, 3]
    return se3_inverse(T_W_M)


def drift_trajectory(T_W_base: np.ndarray, cfg: dict, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Drifted + noisy ``T_W_base`` (N, 4, 4) and the drawn error parameters."""
    n = len(T_W_base)
    rel = se3_inverse(T_W_base[:-1]) @ T_W_base[1:]
    d = np.linalg.norm(rel[:, :3, 3], axis=1) + 0.1 * np.linalg.norm(so3_log(rel[:, :3, :3]), axis=1)
    sign = rng.choice([-1.0, 1.0], 3)
    bias = np.zeros(6)
    bias[0] = sign[0] * cfg["scale_error"] * rng.uniform(0.6, 1.0)
    bias[3:5] = rng.normal(0, np.deg2rad(cfg["tilt_bias_deg_per_m"]), 2)
    bias[5] = sign[1] * np.deg2rad(cfg["yaw_bias_deg_per_m"]) * rng.uniform(0.6, 1.0)
    sig = np.r_[np.full(3, cfg["rw_sigma_t_m"]), np.full(3, np.deg2rad(cfg["rw_sigma_r_deg"]))]
    xi = bias[None] * d[:, None] + sig[None] * np.sqrt(d)[:, None] * rng.normal(size=(n - 1, 6))
    # the scale error acts along the motion: ρ gets scale_error · (relative translation)
    xi[:, :3] = rel[:, :3, 3] * bias[0] + sig[None, :3] * np.sqrt(d)[:, None] * rng.normal(size=(n - 1, 3))
    rel_noisy = rel @ se3_exp(xi)
    out = np.empty_like(T_W_base)
    out[0] = T_W_base[0]
    for i in range(1, n):
        out[i] = out[i - 1] @ rel_noisy[i - 1]
    eta = np.c_[
        rng.normal(0, cfg["pose_sigma_t_m"], (n, 3)),
        rng.normal(0, np.deg2rad(cfg["pose_sigma_r_deg"]), (n, 3)),
    ]
    out = out @ se3_exp(eta)
    params = {
        "scale_error": float(bias[0]),
        "yaw_bias_deg_per_m": float(np.rad2deg(bias[5])),
        "tilt_bias_deg_per_m": np.rad2deg(bias[3:5]),
        "path_length_m": float(d.sum()),
    }
    return out, params
