"""Fair evaluation of a coupling: pose and Sim(3) errors vs truth, and what the frame error does to a cloud.

Refining training poses lowers held-out PSNR unless the test views' poses get the same chance, so
every method's test views start from its own estimate (``N(S·z_k)`` for SfM-based couplings, the SLAM
pose for ``slam_only``) and get the same budget of frozen-field refinement
(:func:`sapling_jax.nerf.pose_refine.refine_poses`; BARF evaluates the same way, 100 steps).

Pose errors are given in the map frame as estimated (absolute: the map is metric and fixed by SLAM)
and after a Sim(3) Umeyama alignment of the camera centres to truth (the usual BARF/CamP protocol).
"""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry import se3_inverse, se3_log, sim3_decompose, umeyama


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
