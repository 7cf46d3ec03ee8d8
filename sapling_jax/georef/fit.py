"""Fit ``T_E_M`` of a session: project fixes, associate, planar fit (paper) or robust fit.

``E`` is the projected Earth frame (Easting, Northing, Up) named by its EPSG code; ``M`` the
session's map frame. The horizontal part follows the paper (yaw + 2D shift); the Up offset is the
median of ``g_z − x_z`` so that the map sits at the fixes' altitude (GNSS height is noisy and
only informs this one number).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sapling_jax.io.errors import InputError
from sapling_jax.io.gnss import GnssFixes
from sapling_jax.io.trajectory import Trajectory

from .associate import antenna_positions, associate
from .checks import check_fixes, check_trajectory
from .planar_fit import baseline_m, fit_planar, huber_refine, planar_to_T, ransac_planar, residuals
from .projection import Projection, make_projection


@dataclass
class GeorefConfig:
    """Options of the fit (``configs/georef/default.yaml`` mirrors these).

    Attributes:
        epsg: None → UTM zone of the fixes; an EPSG code; or ``"enu"`` for a local tangent plane.
        association: ``"interpolate"`` (default) or ``"nearest"`` (the paper).
        max_gap_s: largest pose gap (interpolate) or stamp difference (nearest) accepted.
        first_u: use only the first ``u`` associations (the paper); None → all.
        lever_arm_base: antenna position in the base frame (m).
        robust: RANSAC then Huber IRLS; False → the paper's plain least squares.
        ransac_threshold_m, ransac_iterations, huber_delta_m: robust-fit parameters.
        use_covariance: weight fixes by their inverse horizontal variance when the fixes carry one.
        min_quality: drop fixes whose NMEA quality is below this (0 keeps all).
        min_fixes, min_baseline_m: yaw observability limits.
        time_offset_s: added to the fix stamps (receiver latency: fixes are stamped late).
        estimate_time_offset: search the offset in ``± time_offset_range_s`` (grid of ``time_offset_step_s``
            refined by a parabola) for the lowest inlier RMSE; observable when the speed varies.
    """

    epsg: int | str | None = None
    association: str = "interpolate"
    max_gap_s: float = 0.5
    first_u: int | None = None
    lever_arm_base: tuple[float, float, float] = (0.0, 0.0, 0.0)
    robust: bool = True
    ransac_threshold_m: float = 6.0
    ransac_iterations: int = 500
    huber_delta_m: float = 2.0
    use_covariance: bool = True
    min_quality: int = 1
    min_fixes: int = 10
    min_baseline_m: float = 5.0
    time_offset_s: float = 0.0
    estimate_time_offset: bool = False
    time_offset_range_s: float = 0.3
    time_offset_step_s: float = 0.02
    seed: int = 0

    @classmethod
    def from_mapping(cls, cfg) -> GeorefConfig:
        """From a dict / OmegaConf node holding (a subset of) the fields."""
        names = cls.__dataclass_fields__
        kw = {k: cfg[k] for k in names if k in cfg}
        if kw.get("lever_arm_base") is not None:
            kw["lever_arm_base"] = tuple(float(v) for v in kw["lever_arm_base"])
        return cls(**kw)


@dataclass
class GeorefResult:
    """``T_E_M`` with its projection and fit statistics.

    Attributes:
        T_E_M: 4×4 from the map frame to ``E`` (Easting, Northing, Up in ``projection.epsg``).
        epsg: EPSG code of ``E``.
        projection: the :class:`Projection` (lat/lon ↔ ``E``).
        rmse_m, median_m: horizontal residuals over the inliers.
        n_fixes: fixes associated with a pose; n_inliers: those kept by the robust fit.
        yaw_deg: rotation of ``M`` about Up in ``E`` (counter-clockwise from Easting).
        residuals: per-association table — ``fix_index``, ``t_ns``, ``g`` (K, 3) fix in ``E``,
            ``x_E`` (K, 3) fitted antenna position in ``E``, ``r_xy`` (K, 2), ``inlier`` (K,).
        trajectory_E: the session trajectory ``T_E_base`` in ``E``.
    """

    T_E_M: np.ndarray
    epsg: int
    projection: Projection
    rmse_m: float
    median_m: float
    n_fixes: int
    n_inliers: int
    yaw_deg: float
    residuals: dict
    trajectory_E: Trajectory
    meta: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """The ``georef.json`` body."""
        return {"epsg": self.epsg, **{k: v for k, v in self.projection.describe().items() if k != "epsg"},
                "T_E_M": self.T_E_M, "rmse_m": self.rmse_m, "median_m": self.median_m,
                "n_fixes": self.n_fixes, "n_inliers": self.n_inliers, "yaw_deg": self.yaw_deg, **self.meta}


def fit_T_E_M(traj: Trajectory, fixes: GnssFixes, cfg: GeorefConfig | None = None,
              source: str | Path | None = None) -> GeorefResult:
    """``T_E_M`` from a map trajectory ``T_M_base`` and GNSS fixes on the same clock.

    Raises:
        InputError (naming ``source``): bad stamps/poses, no fixes overlapping the trajectory in time,
            or yaw unobservable (fewer than ``min_fixes`` associations or a baseline under ``min_baseline_m``).
    """
    cfg = cfg or GeorefConfig()
    check_trajectory(traj, source, "trajectory")
    check_fixes(fixes, source)
    if cfg.estimate_time_offset:
        return _fit_time_offset(traj, fixes, cfg, source)
    if cfg.time_offset_s:
        fixes = GnssFixes(fixes.t_ns + int(round(cfg.time_offset_s * 1e9)), fixes.lat_deg, fixes.lon_deg,
                          fixes.alt_m, fixes.cov_enu, fixes.quality, fixes.alt_ref, dict(fixes.meta))
    if cfg.min_quality > 0 and fixes.quality is not None:
        fixes = fixes.subset(np.flatnonzero(fixes.quality >= cfg.min_quality))
        if len(fixes) == 0:
            raise InputError(source, f"no GNSS fix has quality ≥ {cfg.min_quality}")
    t0, t1 = int(traj.t_ns[0]), int(traj.t_ns[-1])
    if fixes.t_ns[-1] < t0 or fixes.t_ns[0] > t1:
        raise InputError(source, f"GNSS fixes ({fixes.t_ns[0]}–{fixes.t_ns[-1]} ns) do not overlap the trajectory "
                                 f"({t0}–{t1} ns) in time: wrong clock or wrong session?")
    proj = make_projection(fixes.lat_deg, fixes.lon_deg, fixes.alt_m, cfg.epsg)
    g_all = proj.forward(fixes.lat_deg, fixes.lon_deg, fixes.alt_m)

    idx, T_M_base = associate(traj, fixes.t_ns, cfg.association, int(round(cfg.max_gap_s * 1e9)))
    if cfg.first_u is not None:
        idx, T_M_base = idx[: cfg.first_u], T_M_base[: cfg.first_u]
    x = antenna_positions(T_M_base, cfg.lever_arm_base)
    g = g_all[idx]
    if len(idx) < cfg.min_fixes:
        raise InputError(source, f"yaw unobservable: only {len(idx)} GNSS fixes associate with poses "
                                 f"(need ≥ {cfg.min_fixes}; max gap {cfg.max_gap_s} s)")
    base = baseline_m(x)
    if base < cfg.min_baseline_m:
        raise InputError(source, f"yaw unobservable: the associated poses span only {base:.2f} m "
                                 f"(need ≥ {cfg.min_baseline_m} m of horizontal baseline)")

    prior_w = np.ones(len(idx))
    if cfg.use_covariance and fixes.cov_enu is not None:
        var_h = 0.5 * (fixes.cov_enu[idx, 0, 0] + fixes.cov_enu[idx, 1, 1])
        prior_w = 1.0 / np.maximum(var_h, 1e-4)
    if cfg.robust:
        inlier = ransac_planar(x, g, cfg.ransac_threshold_m, cfg.ransac_iterations, cfg.seed)
        R, t = fit_planar(x[inlier], g[inlier], prior_w[inlier])
        R, t, _ = huber_refine(x[inlier], g[inlier], R, t, cfg.huber_delta_m, prior_w[inlier])
        # Re-classify every association against the refined fit (RANSAC's set came from 2 points).
        inlier = np.linalg.norm(residuals(x, g, R, t), axis=1) < cfg.ransac_threshold_m
    else:
        inlier = np.ones(len(idx), bool)
        R, t = fit_planar(x, g)
    tz = float(np.median(g[inlier, 2] - x[inlier, 2]))
    T_E_M = planar_to_T(R, t, tz)
    r = residuals(x, g, R, t)
    rn = np.linalg.norm(r, axis=1)[inlier]
    table = {"fix_index": idx, "t_ns": fixes.t_ns[idx], "g": g, "x_E": x @ T_E_M[:3, :3].T + T_E_M[:3, 3],
             "r_xy": r, "inlier": inlier}
    return GeorefResult(
        T_E_M=T_E_M, epsg=proj.epsg, projection=proj, rmse_m=float(np.sqrt(np.mean(rn**2))),
        median_m=float(np.median(rn)), n_fixes=int(len(idx)), n_inliers=int(inlier.sum()),
        yaw_deg=float(np.degrees(np.arctan2(R[1, 0], R[0, 0]))), residuals=table,
        trajectory_E=traj.transformed(T_E_M, frame=f"EPSG:{proj.epsg}"),
        meta={"baseline_m": base, "association": cfg.association, "robust": cfg.robust,
              "alt_ref": fixes.alt_ref, "frame": traj.frame, "time_offset_s": cfg.time_offset_s})


def _fit_time_offset(traj: Trajectory, fixes: GnssFixes, cfg: GeorefConfig, source) -> GeorefResult:
    """Fit at each candidate time offset; keep the lowest inlier RMSE (parabola through the best grid point)."""
    grid = np.arange(-cfg.time_offset_range_s, cfg.time_offset_range_s + 1e-9, cfg.time_offset_step_s)

    def at(dt: float) -> GeorefResult:
        return fit_T_E_M(traj, fixes, replace(cfg, estimate_time_offset=False, time_offset_s=float(dt)), source)

    rmse = np.array([at(dt).rmse_m for dt in grid])
    k = int(np.argmin(rmse))
    dt = grid[k]
    if 0 < k < len(grid) - 1:
        a, b, c = rmse[k - 1], rmse[k], rmse[k + 1]
        denom = a - 2 * b + c
        if denom > 0:
            dt = grid[k] + 0.5 * cfg.time_offset_step_s * (a - c) / denom
    res = at(dt)
    res.meta["time_offset_estimated"] = True
    return res


def fit_session(session, cfg: GeorefConfig | dict | None = None) -> GeorefResult:
    """``T_E_M`` of a :class:`sapling_jax.io.Session` from its ``gnss`` and ``trajectory``."""
    if cfg is None or isinstance(cfg, GeorefConfig):
        gcfg = cfg or GeorefConfig()
    else:
        gcfg = GeorefConfig.from_mapping(cfg)
    root = Path(session.root)
    if session.gnss is None:
        raise InputError(root, "session has no GNSS fixes (gnss.csv or *.nmea)")
    source = session.gnss.meta.get("source", root / "gnss.csv")
    res = fit_T_E_M(session.trajectory, session.gnss, gcfg, source=source)
    res.meta["session"] = session.name
    return res
