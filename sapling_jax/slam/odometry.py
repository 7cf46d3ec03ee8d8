"""Metric odometry edges: consecutive keyframe scans registered to each other.

The SLAM output's relative poses ``T̃_{i,i+1} = T̃_i⁻¹ T̃_{i+1}`` carry its drift (scale error ``s`` along the
motion, a yaw bias per metre, a random walk); the scans themselves are metric. Each step is re-estimated by
scan-to-scan ICP (:func:`.registration.refine`) of scan ``i+1`` onto scan ``i``, started from the SLAM step,
and kept only if it passes the gates: fitness / inlier RMSE, and a deviation from the SLAM step no larger than
the drift can explain (``max_dev_m + max_dev_frac · |t|``, ``max_dev_deg``). A failed step keeps the SLAM edge.
Only points within ``max_range_m`` count (far returns are too sparse for normals at ``voxel_m``).

Two ways to use the steps (``mode``): ``"replace"`` — the ICP steps are the odometry edges (information from
the ICP), right where the scans are dense enough that one step registers better than the SLAM's; ``"calibrate"``
— the SLAM steps stay the edges, corrected by the session's odometry bias estimated from all ICP steps at once
(:func:`calibrate`): ``ΔT̃_i = ΔT_i · Exp(ξ_i)``, ``ξ_i = (s · t_i, β · d_i) + noise`` (scale error ``s`` along
the motion ``t_i``, rotation rates ``β`` per metre ``d_i = |t_i|``), so ``r_i = Log(ΔT̃_i⁻¹ ΔT_i^icp) ≈ −ξ_i``
and least squares over every gated step gives ``ŝ, β̂``; each component is applied only where it exceeds
``min_sigmas`` standard errors. A per-step ICP error ``σ`` then enters as ``σ / √N`` — sparse scans (a 120-column
LiDAR, a Livox) that register 15–20 mm off per step still calibrate a 0.5 % scale error. On the ``plot``
preset (three 500 m lawnmower sessions) the merged keyframes' RMSE vs truth is 16.8 cm with the SLAM steps,
7.0 cm with ``replace`` and 3.0 cm with ``calibrate`` (after an SE(3) fit both are ≈ 2 cm: with ``replace`` the
per-step ICP roll/pitch error, 0.02–0.03°, tilts the map about the anchor); fitted scale errors 0.31 / −0.45 /
0.48 % (simulated 0.38 / −0.54 / 0.53 %), yaw rates within 0.002°/m of the simulated ones.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sapling_jax.geometry import se3_exp, se3_inverse, se3_log, so3_angle

from .registration import Prepared, RegistrationConfig, prepare, refine


def _icp_defaults() -> RegistrationConfig:
    # 0.3 m voxels, correspondences 0.9 m (0.9 m voxels) → 0.1 m: 2 mm / 0.008° yaw per 3.6 m step on the plot
    # preset (SLAM steps: 12 mm) at 0.2 s CPU; 0.2 m voxels: no better at 1.7x the time, 0.1 m: local minima
    return RegistrationConfig(voxel_m=0.3, max_corr_m=0.3, fine_corr_m=0.1, icp_iterations=30, coarse_factors=(3.0,),
                              full_res_coarse_pass=False)


@dataclass
class MetricOdometryConfig:
    """Scan-to-scan odometry options; ``information_scale`` multiplies open3d's ICP information (R, t)."""

    enabled: bool = True
    mode: str = "calibrate"
    min_sigmas: float = 3.0
    max_range_m: float = 30.0
    registration: RegistrationConfig = field(default_factory=_icp_defaults)
    min_fitness: float = 0.1
    max_rmse_m: float = 0.08
    max_dev_m: float = 0.1
    max_dev_frac: float = 0.03
    max_dev_deg: float = 1.0
    information_scale: float = 1.0


@dataclass
class Step:
    """One odometry step ``T_i_j`` (scan ``j = i+1`` into keyframe ``i``'s base frame) and its verdict."""

    i: int
    T_i_j: np.ndarray
    information: np.ndarray | None
    fitness: float
    rmse_m: float
    ok: bool
    reason: str


def _prepared(scan: np.ndarray, cfg: MetricOdometryConfig) -> Prepared | None:
    """The scan's points within ``max_range_m``, downsampled with normals; None with fewer than 10 of them."""
    near = scan[np.linalg.norm(scan, axis=1) <= cfg.max_range_m]
    return prepare(near, cfg.registration, features=False) if len(near) >= 10 else None


def _register(tgt: Prepared | None, src: Prepared | None, T_slam: np.ndarray, cfg: MetricOdometryConfig,
              i: int) -> Step:
    if tgt is None or src is None:
        return Step(i, T_slam, None, 0.0, float("nan"), False, "fewer than 10 points within range")
    res = refine(src, tgt, T_slam, cfg.registration)
    D = se3_inverse(T_slam) @ res.T_target_source
    dev_m, dev_deg = float(np.linalg.norm(D[:3, 3])), float(np.degrees(so3_angle(D[:3, :3])))
    tol_m = cfg.max_dev_m + cfg.max_dev_frac * float(np.linalg.norm(T_slam[:3, 3]))
    if res.fitness < cfg.min_fitness:
        reason = f"fitness {res.fitness:.2f} < {cfg.min_fitness}"
    elif res.rmse_m > cfg.max_rmse_m:
        reason = f"ICP rmse {res.rmse_m:.3f} m > {cfg.max_rmse_m} m"
    elif dev_m > tol_m or dev_deg > cfg.max_dev_deg:
        reason = f"deviation {dev_m:.3f} m / {dev_deg:.2f}° from the SLAM step (tolerance {tol_m:.3f} m / " \
                 f"{cfg.max_dev_deg}°)"
    else:
        return Step(i, res.T_target_source, cfg.information_scale * res.information, res.fitness, res.rmse_m, True,
                    "icp")
    return Step(i, T_slam, None, res.fitness, res.rmse_m, False, reason)


def register_step(scan_i: np.ndarray, scan_j: np.ndarray, T_slam: np.ndarray, cfg: MetricOdometryConfig,
                  i: int = 0) -> Step:
    """ICP of ``scan_j`` onto ``scan_i`` (both in their base frames) from the SLAM step ``T_slam = T̃_i⁻¹ T̃_j``."""
    return _register(_prepared(scan_i, cfg), _prepared(scan_j, cfg), T_slam, cfg, i)


def session_steps(T_Mk: np.ndarray, scan: Callable[[int], np.ndarray], cfg: MetricOdometryConfig,
                  on_step: Callable[[], None] | None = None) -> list[Step]:
    """The ``len(T_Mk) − 1`` consecutive steps of one session (keyframe poses ``T_Mk``, scans ``scan(i)``);
    each scan is prepared once, as the source of one step and the target of the next."""
    steps = []
    tgt = _prepared(scan(0), cfg) if len(T_Mk) > 1 else None
    for i in range(len(T_Mk) - 1):
        src = _prepared(scan(i + 1), cfg)
        steps.append(_register(tgt, src, se3_inverse(T_Mk[i]) @ T_Mk[i + 1], cfg, i))
        tgt = src
        if on_step is not None:
            on_step()
    return steps


@dataclass
class Calibration:
    """A session's odometry bias: scale error ``s``, rotation rates ``β`` (rad/m), their standard errors, which
    components were applied, and the number of ICP steps it rests on."""

    scale: float
    rot_rate: np.ndarray
    scale_se: float
    rot_rate_se: np.ndarray
    applied: np.ndarray
    n_steps: int

    def summary(self) -> dict:
        return {"scale_error": self.scale, "scale_error_se": self.scale_se,
                "rot_rate_deg_per_m": np.degrees(self.rot_rate).tolist(),
                "rot_rate_se_deg_per_m": np.degrees(self.rot_rate_se).tolist(),
                "applied": [bool(a) for a in self.applied], "n_steps": self.n_steps}


def calibrate(T_slam: np.ndarray, steps: list[Step], min_sigmas: float = 3.0) -> tuple[np.ndarray, Calibration]:
    """Bias-corrected SLAM steps ``ΔT̃_i · Exp(−(ŝ t̃_i, β̂ d_i))`` (N, 4, 4) from the steps ``T_slam`` (N, 4, 4)
    and their ICP re-estimates (only ``ok`` ones count; two passes, the second without > 3·MAD outliers)."""
    d = np.linalg.norm(T_slam[:, :3, 3], axis=1)
    use = np.array([st.ok for st in steps], bool) & (d > 1e-3)
    r = se3_log(se3_inverse(T_slam) @ np.stack([st.T_i_j for st in steps]))
    scale, beta, se_s, se_b = 0.0, np.zeros(3), np.inf, np.full(3, np.inf)
    for rnd in range(2):
        if use.sum() < 3:
            break
        t, rho, phi, dd = T_slam[use, :3, 3], r[use, :3], r[use, 3:], d[use]
        scale = -float(np.sum(rho * t) / np.sum(t * t))
        beta = -(phi * dd[:, None]).sum(0) / np.sum(dd**2)
        e_t, e_r = rho + scale * t, phi + beta[None] * dd[:, None]
        se_s = float(np.sqrt(np.sum(e_t**2) / max(3 * len(dd) - 1, 1) / np.sum(t * t)))
        se_b = np.sqrt(np.sum(e_r**2, 0) / max(len(dd) - 1, 1) / np.sum(dd**2))
        if rnd == 0:  # drop registrations far off the bias model (> 3 MAD), then fit again
            res = np.linalg.norm(e_t, axis=1)
            mad = 1.4826 * np.median(np.abs(res - np.median(res))) + 1e-12
            use[np.flatnonzero(use)[res > np.median(res) + 3 * mad]] = False
    applied = np.r_[abs(scale) > min_sigmas * se_s, np.abs(beta) > min_sigmas * se_b]
    xi = np.concatenate([applied[0] * scale * T_slam[:, :3, 3], (applied[1:] * beta)[None] * d[:, None]], 1)
    return T_slam @ se3_exp(-xi), Calibration(scale, beta, se_s, se_b, applied, int(use.sum()))
