"""Geo-referencing on real data: comma2k19 u-blox fixes vs the fused ECEF trajectory, NMEA fixes."""

from __future__ import annotations

import numpy as np
import pytest
from pyproj import Transformer

from sapling_jax.geometry import quat_wxyz_to_R
from sapling_jax.georef import GeorefConfig, fit_T_E_M, make_projection
from sapling_jax.io import GnssFixes, Trajectory

try:
    from tests.conftest import real_path
except ImportError:  # pytest run with tests/ on sys.path
    from conftest import real_path


def comma_local(yaw_deg: float, shift: tuple[float, float, float]):
    """The fused ECEF trajectory of comma2k19 as UTM truth, and re-expressed in a local map frame M by a known
    gravity-aligned ``T_M_E`` (yaw about Up + shift); plus the raw u-blox fixes on the same clock."""
    d = real_path("comma2k19_example1")
    pos = np.load(d / "global_pose" / "frame_positions.npy")
    quat = np.load(d / "global_pose" / "frame_orientations.npy")  # w x y z, body → ECEF
    t_ns = np.round(np.load(d / "global_pose" / "frame_times.npy") * 1e9).astype(np.int64)
    gv = np.load(d / "processed_log" / "GNSS" / "live_gnss_ublox" / "value.npy")
    gt = np.round(np.load(d / "processed_log" / "GNSS" / "live_gnss_ublox" / "t.npy") * 1e9).astype(np.int64)
    lon, lat, h = Transformer.from_crs(4978, 4979, always_xy=True).transform(*pos.T)
    proj = make_projection(lat, lon, h)
    p_E = proj.forward(lat, lon, h)
    a = np.radians(yaw_deg)
    T_M_E = np.eye(4)
    T_M_E[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T_M_E[:3, 3] = -T_M_E[:3, :3] @ p_E[0] + np.asarray(shift)
    T = np.tile(np.eye(4), (len(t_ns), 1, 1))
    T[:, :3, :3] = quat_wxyz_to_R(quat)  # orientation is not used by the fit (no lever arm)
    T[:, :3, 3] = p_E @ T_M_E[:3, :3].T + T_M_E[:3, 3]
    fixes = GnssFixes(gt, gv[:, 0], gv[:, 1], gv[:, 4], alt_ref="msl")
    return Trajectory(t_ns, T, frame="M"), fixes, p_E, T_M_E, proj


def max_error(res, traj, p_E):
    return float(np.linalg.norm((traj.positions @ res.T_E_M[:3, :3].T + res.T_E_M[:3, 3] - p_E)[:, :2], axis=1).max())


@pytest.mark.real
@pytest.mark.parametrize("robust", [True, False])
def test_comma2k19_recovers_applied_yaw_and_shift(robust):
    yaw = 37.0
    traj, fixes, p_E, T_M_E, proj = comma_local(yaw, (12.0, -40.0, 3.0))
    res = fit_T_E_M(traj, fixes, GeorefConfig(robust=robust))
    assert res.epsg == proj.epsg == 32610  # San Francisco Bay area: UTM 10N
    assert res.n_fixes > 500
    # T_E_M should undo T_M_E: yaw −37°, and map points land near their true UTM position. The remaining
    # ~1.4 m is along-track: the u-blox fixes are stamped ~60–80 ms late (see the time-offset test).
    assert abs(res.yaw_deg + yaw) < 0.5, res.yaw_deg
    err = max_error(res, traj, p_E)
    assert err < 2.0, err
    assert res.median_m < 2.0 and res.rmse_m < 3.0
    print(f"comma2k19 robust={robust}: rmse {res.rmse_m:.3f} m, median {res.median_m:.3f} m, yaw {res.yaw_deg:.4f}° "
          f"(truth {-yaw}°), max position error {err:.3f} m, inliers {res.n_inliers}/{res.n_fixes}")


@pytest.mark.real
def test_comma2k19_time_offset_estimate_brings_the_error_under_a_metre():
    traj, fixes, p_E, _, _ = comma_local(37.0, (12.0, -40.0, 3.0))
    cfg = GeorefConfig(estimate_time_offset=True, time_offset_range_s=0.15, time_offset_step_s=0.03)
    res = fit_T_E_M(traj, fixes, cfg)
    err = max_error(res, traj, p_E)
    assert -0.12 < res.meta["time_offset_s"] < -0.03, res.meta["time_offset_s"]
    assert err < 1.0 and abs(res.yaw_deg + 37.0) < 0.5
    print(f"comma2k19 with latency estimate {res.meta['time_offset_s'] * 1e3:.1f} ms: rmse {res.rmse_m:.3f} m, "
          f"max position error {err:.3f} m, yaw {res.yaw_deg:.4f}°")


@pytest.mark.real
def test_comma2k19_nearest_vs_interpolated_association():
    traj, fixes, p_E, _, _ = comma_local(-120.0, (0.0, 0.0, 0.0))
    near = fit_T_E_M(traj, fixes, GeorefConfig(association="nearest", max_gap_s=0.05))
    interp = fit_T_E_M(traj, fixes, GeorefConfig(association="interpolate"))
    assert abs(near.yaw_deg - 120.0) < 1.0 and abs(interp.yaw_deg - 120.0) < 1.0
    # at ~20 m/s a 25 ms nearest-stamp error is ~0.5 m along-track: interpolation must not be worse
    assert interp.rmse_m <= near.rmse_m + 0.05
