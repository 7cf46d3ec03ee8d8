"""The "SLAM output": the true trajectory with drift and noise, expressed in the session's own map frame.

Map frame: VILENS starts its map at the first pose, gravity-aligned (the IMU fixes roll and pitch), so
``T_M_W`` is the inverse of the first true base pose with its roll and pitch removed — each session
thus has its own random SE(3) (yaw + translation) offset from W.

Drift: each true relative motion ``ΔT_i = T_{i-1}⁻¹ T_i`` over path length ``d_i`` (m) is perturbed,
``ΔT̃_i = ΔT_i · Exp(ξ_i)``, ``ξ_i = b_i + σ·√d_i·n_i`` with twist ``ξ = (ρ, φ)``: per-session biases
``b_i = (s·t_i, β·d_i)`` (scale error ``s`` along the motion ``t_i``, yaw rate and small roll/pitch
rates ``β`` per metre) plus random walk ``σ = (σ_t, σ_t, σ_t, σ_r, σ_r, σ_r)``; the drifted poses are
the composition ``T̃_i = T̃_{i-1} ΔT̃_i``. On top, each written pose gets white noise ``Exp(η)``
(``pose_sigma_t_m``, ``pose_sigma_r_deg``) that does not accumulate (the jitter of the estimator).
With the presets' values (s ≈ 0.4–0.6 %, yaw 0.009–0.015°/m, σ_t 2 mm/√m, σ_r 0.02°/√m, jitter
4 mm / 0.05°) a 300 m lawnmower ends ≈ 0.5–0.8 % off (median 0.65 %), a 40 m walk a few cm.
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
    sign = rng.choice([-1.0, 1.0], 2)
    scale = sign[0] * cfg["scale_error"] * rng.uniform(0.6, 1.0)
    b_rot = np.r_[
        rng.normal(0, np.deg2rad(cfg["tilt_bias_deg_per_m"]), 2),
        sign[1] * np.deg2rad(cfg["yaw_bias_deg_per_m"]) * rng.uniform(0.6, 1.0),
    ]
    sig = np.r_[np.full(3, cfg["rw_sigma_t_m"]), np.full(3, np.deg2rad(cfg["rw_sigma_r_deg"]))]
    # ρ: scale error along the motion (s · Δt) + random walk; φ: tilt/yaw bias per metre + random walk
    bias = np.concatenate([scale * rel[:, :3, 3], b_rot[None] * d[:, None]], 1)
    xi = bias + sig[None] * np.sqrt(d)[:, None] * rng.normal(size=(n - 1, 6))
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
        "scale_error": float(scale),
        "yaw_bias_deg_per_m": float(np.rad2deg(b_rot[2])),
        "tilt_bias_deg_per_m": np.rad2deg(b_rot[:2]),
        "path_length_m": float(d.sum()),
    }
    return out, params
