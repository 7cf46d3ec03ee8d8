"""Controlled pose errors for the coupling ablation: SLAM noise, an SfM reconstruction, a bad Umeyama.

From true camera poses ``T_M_cam`` (map frame):

- SLAM camera poses ``y_k = T_M_cam_k · exp(ε_k)``, ``ε_k ~ N(0, diag(σ_t² I, σ_r² I))`` plus an optional
  smooth drift (a translation random walk along the capture order);
- SfM poses ``z_k = N(S_true^{-1} · T_M_cam_k · exp(η_k))`` in an arbitrary SfM frame F with scale
  ``1/s_true`` (SfM is locally accurate: small ``η``);
- a deliberately wrong initial similarity ``S0 = Δ·S_U`` (scale × (1 ± f), rotation by ``α`` about a
  random axis through the SfM cameras' centroid in the map) standing for a poor loose alignment.
"""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry import se3_exp, sim3_decompose, sim3_inverse, sim3_matrix, so3_exp


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (from a random unit quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def noisy_poses(T: np.ndarray, sigma_t_m: float, sigma_r_deg: float, rng: np.random.Generator,
                drift_m_per_frame: float = 0.0) -> np.ndarray:
    """``T_k · exp(ε_k)`` with white noise ``ε`` and a random-walk translation drift (map frame)."""
    T = np.asarray(T, np.float64)
    n = len(T)
    eps = np.concatenate([rng.normal(0, sigma_t_m, (n, 3)), rng.normal(0, np.deg2rad(sigma_r_deg), (n, 3))], 1)
    out = T @ se3_exp(eps)
    if drift_m_per_frame > 0:
        out[:, :3, 3] += np.cumsum(rng.normal(0, drift_m_per_frame, (n, 3)), axis=0)
    return out


def random_sim3(rng: np.random.Generator, scale_range=(0.2, 5.0), t_scale: float = 10.0) -> np.ndarray:
    """An arbitrary similarity (random rotation, log-uniform scale, translation up to ``t_scale``)."""
    s = float(np.exp(rng.uniform(*np.log(scale_range))))
    return sim3_matrix(s, random_rotation(rng), rng.uniform(-t_scale, t_scale, 3))


def sfm_from_truth(T_M_cam: np.ndarray, S_M_F: np.ndarray, sigma_t_m: float, sigma_r_deg: float,
                   rng: np.random.Generator) -> np.ndarray:
    """SfM camera poses ``z_k = T_F_cam_k`` (rigid, F units) with ``S_M_F · z_k ≈ T_M_cam_k`` up to scale."""
    T = noisy_poses(T_M_cam, sigma_t_m, sigma_r_deg, rng)
    s, R, t = sim3_decompose(S_M_F)
    Sinv = sim3_inverse(S_M_F)
    z = np.tile(np.eye(4), (len(T), 1, 1))
    z[:, :3, :3] = R.T @ T[:, :3, :3]
    z[:, :3, 3] = T[:, :3, 3] @ Sinv[:3, :3].T + Sinv[:3, 3]
    return z


def perturb_sim3(S_M_F: np.ndarray, centre_M: np.ndarray, scale_frac: float, rot_deg: float,
                 rng: np.random.Generator) -> np.ndarray:
    """``Δ·S`` with ``Δ`` scaling by ``1 ± scale_frac`` (random sign) and rotating by ``rot_deg`` about a
    random axis, both about ``centre_M`` (so the dome is scaled and turned in place, not flung away)."""
    sign = 1.0 if rng.uniform() < 0.5 else -1.0
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    dR = so3_exp(np.deg2rad(rot_deg) * axis)
    ds = 1.0 + sign * scale_frac
    c = np.asarray(centre_M, np.float64)
    delta = sim3_matrix(ds, dR, c - ds * dR @ c)
    return delta @ np.asarray(S_M_F, np.float64)
