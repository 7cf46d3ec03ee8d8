"""Loose coupling: the Sim(3) ``S_M_F`` from the SfM frame ``F`` into the metric map frame ``M``.

Camera centres ``c^F_i`` of the registered images are paired with the SLAM camera centres
``c^M_i`` at the same stamps, and robust Umeyama finds ``c^M ≈ s R c^F + t``. Applying ``S_M_F``
to every SfM camera and sparse point gives the poses ``Z^{M}`` in metres (the paper's loose
coupling: COLMAP poses scaled and aligned to the SLAM trajectory).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sapling_jax.geometry import DegenerateError, robust_umeyama, sim3_matrix, so3_log
from sapling_jax.geometry.sim3 import sim3_transform_points


@dataclass
class Alignment:
    """A robust Sim(3) fit ``S_M_F`` (4×4, top-left block ``s R``) and its residuals.

    ``residuals_m`` are ``‖S_M_F c^F_i − c^M_i‖`` for every pair used; ``rmse_m`` / ``median_m``
    are over the inliers (units of the target frame, metres for a SLAM map).
    """

    S_M_F: np.ndarray
    scale: float
    inliers: np.ndarray
    residuals_m: np.ndarray
    threshold_m: float

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())

    @property
    def rmse_m(self) -> float:
        r = self.residuals_m[self.inliers]
        return float(np.sqrt(np.mean(r**2))) if len(r) else float("nan")

    @property
    def median_m(self) -> float:
        r = self.residuals_m[self.inliers]
        return float(np.median(r)) if len(r) else float("nan")


def scene_extent(points: np.ndarray) -> float:
    """RMS distance of ``points`` (N, 3) from their centroid: the scene size that relative errors use."""
    points = np.asarray(points, dtype=np.float64)
    return float(np.sqrt(np.mean(np.sum((points - points.mean(0)) ** 2, axis=1))))


def align_to_slam(
    T_F_cam: np.ndarray,
    T_M_cam: np.ndarray,
    threshold_m: float | None = 0.1,
    threshold_rel: float = 0.05,
    iterations: int = 1000,
    seed: int = 0,
    min_spread: float = 0.01,
    mad_k: float | None = 3.0,
    min_threshold_frac: float = 0.3,
) -> Alignment:
    """Robust Umeyama ``c^M ≈ s R c^F + t`` over the centres of paired camera poses (N, 4, 4).

    The inlier threshold is ``threshold_m`` in target units, or ``threshold_rel`` × the target's
    :func:`scene_extent` when ``threshold_m`` is None (a reference of unknown scale). With ``mad_k``
    the fit is repeated with the threshold tightened to ``mad_k · σ``, ``σ = 1.4826 · median`` of the
    first fit's inlier residuals (the MAD estimate of their spread), no lower than ``min_threshold_frac``
    of the first threshold: a fixed 0.1 m lets a wrong registration 8–10 cm off its SLAM centre weigh in
    when the good ones sit within ~1.5 cm (plot preset: σ ≈ 1.5 cm, tightened threshold ≈ 4.5 cm).
    Raises ``sapling_jax.geometry.DegenerateError`` for < 3 pairs or (near-)collinear centres: the
    second singular value of the centred target centres below ``min_spread`` × the first leaves the
    rotation about their line unobservable (noise would pick it).
    """
    c_F = np.asarray(T_F_cam, dtype=np.float64).reshape(-1, 4, 4)[:, :3, 3]
    c_M = np.asarray(T_M_cam, dtype=np.float64).reshape(-1, 4, 4)[:, :3, 3]
    if len(c_M) >= 3:
        sv = np.linalg.svd(c_M - c_M.mean(0), compute_uv=False)
        if sv[1] < min_spread * sv[0]:
            raise DegenerateError(
                f"camera centres are (nearly) collinear: spread ratio {sv[1] / sv[0]:.2g} < {min_spread} "
                f"over {len(c_M)} cameras; the rotation about their line is unobservable")
    thr = float(threshold_m) if threshold_m is not None else threshold_rel * scene_extent(c_M)
    # fit on centred sets (map coordinates may be UTM-sized), then move the translation back
    mu_F, mu_M = c_F.mean(0), c_M.mean(0)
    R, t, s, inliers = robust_umeyama(c_F - mu_F, c_M - mu_M, with_scale=True, threshold=thr, iterations=iterations,
                                      seed=seed)
    if mad_k is not None:
        r = np.linalg.norm(s * (c_F - mu_F) @ R.T + t - (c_M - mu_M), axis=1)
        tight = min(thr, max(min_threshold_frac * thr, mad_k * 1.4826 * float(np.median(r[inliers]))))
        if tight < thr and (r < tight).sum() >= 3:
            try:
                R, t, s, inliers = robust_umeyama(c_F - mu_F, c_M - mu_M, with_scale=True, threshold=tight,
                                                  iterations=iterations, seed=seed)
                thr = tight
            except DegenerateError:  # the tight inliers alone are degenerate: keep the first fit
                pass
    S = sim3_matrix(s, R, t + mu_M - s * R @ mu_F)
    residuals = np.linalg.norm(sim3_transform_points(S, c_F) - c_M, axis=1)
    return Alignment(S, float(s), np.asarray(inliers, bool), residuals, thr)


def apply_to_poses(S_M_F: np.ndarray, T_F_cam: np.ndarray) -> np.ndarray:
    """Camera poses ``T_M_cam`` (…, 4, 4) from ``T_F_cam``: rotation ``R R_F_cam``, centre ``S c^F``.

    The scale moves the centres only; the result is a rigid pose again.
    """
    S_M_F = np.asarray(S_M_F, dtype=np.float64)
    T_F_cam = np.asarray(T_F_cam, dtype=np.float64)
    sR = S_M_F[:3, :3]
    s = np.cbrt(np.linalg.det(sR))
    out = np.array(T_F_cam, copy=True)
    out[..., :3, :3] = (sR / s) @ T_F_cam[..., :3, :3]
    out[..., :3, 3] = T_F_cam[..., :3, 3] @ sR.T + S_M_F[:3, 3]
    return out


def rotation_errors_deg(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """Angle of ``R_a^T R_b`` in degrees for pose stacks (N, 4, 4)."""
    dR = np.swapaxes(T_a[:, :3, :3], -1, -2) @ T_b[:, :3, :3]
    return np.degrees(np.linalg.norm(so3_log(dR), axis=-1))
