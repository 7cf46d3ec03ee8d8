"""Geo-referencing against analytic answers and a synthetic walk with known ``T_E_M``."""

from __future__ import annotations

import numpy as np
import pytest
from pyproj import Geod

from sapling_jax.georef import GeorefConfig, fit_T_E_M, make_projection, utm_epsg
from sapling_jax.georef.planar_fit import fit_planar, ransac_planar, rot2
from sapling_jax.io import GnssFixes, InputError, Trajectory

WYTHAM = (51.7735, -1.3380)


@pytest.mark.parametrize("lat,lon,epsg", [
    (51.7735, -1.3380, 32630),   # Wytham Woods, UK
    (60.17, 24.94, 32635),       # Helsinki
    (60.39, 5.32, 32632),        # Bergen: the 32V exception (would be 31 by longitude)
    (78.22, 15.65, 32633),       # Longyearbyen: Svalbard 33X
    (-33.87, 151.21, 32756),     # Sydney: southern hemisphere
    (37.72, -122.47, 32610),     # San Francisco
])
def test_utm_zone(lat, lon, epsg):
    assert utm_epsg(lat, lon) == epsg


def test_enu_projection_matches_geodesic_distances():
    """100 m due north / 50 m due east of the ENU origin land at (0, 100) / (50, 0) (pyproj.Geod as reference)."""
    lat0, lon0 = WYTHAM
    proj = make_projection(np.array([lat0]), np.array([lon0]), np.array([120.0]), "enu")
    geod = Geod(ellps="WGS84")
    lon_n, lat_n, _ = geod.fwd(lon0, lat0, 0.0, 100.0)
    lon_e, lat_e, _ = geod.fwd(lon0, lat0, 90.0, 50.0)
    xyz = proj.forward([lat_n, lat_e, lat0], [lon_n, lon_e, lon0], [120.0, 120.0, 121.0])
    np.testing.assert_allclose(xyz[0, :2], [0.0, 100.0], atol=2e-3)
    np.testing.assert_allclose(xyz[1, :2], [50.0, 0.0], atol=2e-3)
    np.testing.assert_allclose(xyz[2], [0.0, 0.0, 1.0], atol=1e-6)
    assert proj.epsg == 4979 and proj.describe()["kind"] == "enu"
    lat, lon, alt = proj.inverse(xyz)
    np.testing.assert_allclose(lat, [lat_n, lat_e, lat0], atol=1e-10)


def test_utm_projection_scale_agrees_with_geodesic():
    lat0, lon0 = WYTHAM
    geod = Geod(ellps="WGS84")
    lon1, lat1, _ = geod.fwd(lon0, lat0, 37.0, 500.0)
    proj = make_projection(np.array([lat0]), np.array([lon0]))
    p = proj.forward([lat0, lat1], [lon0, lon1], [0.0, 0.0])
    # grid distance = geodesic distance × point scale factor (≈ 0.9996–1.0004 in a UTM zone)
    assert abs(np.linalg.norm(p[1, :2] - p[0, :2]) / 500.0 - 1.0) < 1e-3
    assert proj.epsg == 32630


def test_planar_fit_exact_and_ransac_rejects_outliers():
    rng = np.random.default_rng(1)
    x = rng.uniform(-30, 30, (200, 2))
    R, t = rot2(np.radians(-71.0)), np.array([620_500.0, 5_737_200.0])
    g = x @ R.T + t
    R_fit, t_fit = fit_planar(x, g)
    np.testing.assert_allclose(R_fit, R, atol=1e-12)
    np.testing.assert_allclose(t_fit, t, atol=1e-6)
    bad = rng.random(200) < 0.3
    g_noisy = g + rng.normal(0, 0.5, g.shape)
    g_noisy[bad] += rng.uniform(15, 40, (bad.sum(), 2)) * rng.choice([-1, 1], (bad.sum(), 2))
    inl = ransac_planar(x, g_noisy, threshold_m=3.0, iterations=300)
    assert not (inl & bad).any() and inl[~bad].mean() > 0.95


def walk(seed=0, noise_m=2.5, outlier_frac=0.05, n_loops=3):
    """A 60 × 40 m lawnmower walk at 1 m/s in W, 10 Hz poses, 2 Hz GNSS with noise + outliers.

    Returns the map trajectory ``T_M_base``, the fixes, and the true ``T_E_M``.
    """
    rng = np.random.default_rng(seed)
    legs = []
    for k in range(2 * n_loops):
        y = 40.0 * k / (2 * n_loops - 1)
        xs = np.linspace(0, 60, 600) if k % 2 == 0 else np.linspace(60, 0, 600)
        legs.append(np.c_[xs, np.full(600, y), 0.1 * np.sin(xs / 7)])
    p_W = np.concatenate(legs)
    t_ns = np.int64(1_700_000_000 * 10**9) + np.arange(len(p_W), dtype=np.int64) * 100_000_000
    proj = make_projection(np.array([WYTHAM[0]]), np.array([WYTHAM[1]]))
    e0 = proj.forward([WYTHAM[0]], [WYTHAM[1]], [110.0])[0]
    T_E_W = np.eye(4)
    T_E_W[:2, :2] = rot2(np.radians(23.0))
    T_E_W[:3, 3] = e0
    T_M_W = np.eye(4)
    T_M_W[:2, :2] = rot2(np.radians(rng.uniform(-180, 180)))
    T_M_W[:3, 3] = rng.uniform(-100, 100, 3)
    T_E_M = T_E_W @ np.linalg.inv(T_M_W)
    T = np.tile(np.eye(4), (len(p_W), 1, 1))
    T[:, :3, 3] = p_W @ T_M_W[:3, :3].T + T_M_W[:3, 3]
    traj = Trajectory(t_ns, T, frame="M")
    t_fix = t_ns[::5] + 13_000_000  # 2 Hz, not on the pose stamps
    p_fix_W = np.interp(t_fix, t_ns, p_W[:, 0]), np.interp(t_fix, t_ns, p_W[:, 1]), np.interp(t_fix, t_ns, p_W[:, 2])
    g = np.c_[p_fix_W] @ T_E_W[:3, :3].T + T_E_W[:3, 3]
    g[:, :2] += rng.normal(0, noise_m / np.sqrt(2), (len(g), 2))  # noise_m is the horizontal RMS
    bad = rng.random(len(g)) < outlier_frac
    g[bad, :2] += rng.uniform(20, 50, (bad.sum(), 2)) * rng.choice([-1, 1], (bad.sum(), 2))
    lat, lon, alt = proj.inverse(g)
    return traj, GnssFixes(t_fix, lat, lon, alt), T_E_M


def pose_error(res, traj, T_E_M_true):
    d = traj.positions @ (res.T_E_M[:3, :3] - T_E_M_true[:3, :3]).T + res.T_E_M[:3, 3] - T_E_M_true[:3, 3]
    return float(np.linalg.norm(d[:, :2], axis=1).max())


@pytest.mark.parametrize("noise_m", [2.0, 3.0])
def test_T_E_M_within_a_metre_with_2_to_3_m_noise_and_outliers(noise_m):
    traj, fixes, T_E_M = walk(seed=int(noise_m), noise_m=noise_m)
    res = fit_T_E_M(traj, fixes, GeorefConfig())
    err = pose_error(res, traj, T_E_M)
    yaw_true = np.degrees(np.arctan2(T_E_M[1, 0], T_E_M[0, 0]))
    assert err < 1.0, err
    assert abs(res.yaw_deg - yaw_true) < 1.0
    assert res.epsg == 32630 and res.n_inliers < res.n_fixes  # the outliers were found
    # plain least squares (the paper) is pulled by the outliers
    plain = fit_T_E_M(traj, fixes, GeorefConfig(robust=False))
    assert pose_error(plain, traj, T_E_M) > err
    print(f"noise {noise_m} m: T_E_M max position error {err:.3f} m (robust) vs {pose_error(plain, traj, T_E_M):.3f} m "
          f"(plain), yaw error {res.yaw_deg - yaw_true:+.3f}°, rmse {res.rmse_m:.2f} m")


def test_paper_first_u_nearest_association():
    traj, fixes, T_E_M = walk(seed=5, noise_m=2.0, outlier_frac=0.0)
    res = fit_T_E_M(traj, fixes, GeorefConfig(association="nearest", max_gap_s=0.05, first_u=200, robust=False))
    assert res.n_fixes == 200 and pose_error(res, traj, T_E_M) < 1.5


def test_lever_arm_is_applied_in_the_base_frame():
    traj, fixes, T_E_M = walk(seed=2, noise_m=0.0, outlier_frac=0.0)
    # bodies face along the walk (yaw flips on alternate legs), antenna 1.5 m to the body's right
    v = np.gradient(traj.positions[:, :2], axis=0)
    yaw = np.arctan2(v[:, 1], v[:, 0])
    lever = np.array([0.0, -1.5, 0.3])
    T = traj.T.copy()
    T[:, :2, :2] = np.stack([rot2(a) for a in yaw])
    T[:, :3, 3] -= np.einsum("nij,j->ni", T[:, :3, :3], lever)  # base origin = antenna − R·lever
    shifted = Trajectory(traj.t_ns, T, frame="M")
    res = fit_T_E_M(shifted, fixes, GeorefConfig(lever_arm_base=tuple(lever)))
    assert res.rmse_m < 0.05 and pose_error(res, traj, T_E_M) < 0.05
    without = fit_T_E_M(shifted, fixes, GeorefConfig())
    assert without.rmse_m > 1.0  # ±1.5 m on alternate legs cannot be absorbed by one rigid transform


def _fixes_like(fixes, t_ns):
    return GnssFixes(t_ns, fixes.lat_deg[: len(t_ns)], fixes.lon_deg[: len(t_ns)], fixes.alt_m[: len(t_ns)])


def test_bad_inputs_raise_one_clear_error():
    traj, fixes, _ = walk(seed=3)
    late = _fixes_like(fixes, fixes.t_ns + np.int64(3600 * 10**9))
    with pytest.raises(InputError, match="do not overlap the trajectory"):
        fit_T_E_M(traj, late, source="gnss.csv")
    with pytest.raises(InputError, match=r"yaw unobservable: only 6 GNSS fixes"):
        fit_T_E_M(traj, fixes.subset(np.arange(6)))
    with pytest.raises(InputError, match=r"yaw unobservable: the associated poses span only"):
        fit_T_E_M(traj, fixes.subset(np.arange(10)))  # 4.5 s at 1 m/s: 4.5 m of baseline
    t = fixes.t_ns.copy()
    t[[10, 11]] = t[[11, 10]]
    with pytest.raises(InputError, match="unsorted timestamps at rows 10 and 11"):
        fit_T_E_M(traj, _fixes_like(fixes, t))
    t = fixes.t_ns.copy()
    t[21] = t[20]
    with pytest.raises(InputError, match="duplicate timestamps at rows 20 and 21"):
        fit_T_E_M(traj, _fixes_like(fixes, t))
    T = traj.T.copy()
    T[7, 0, 3] = np.nan
    with pytest.raises(InputError, match="pose 7 .* not finite"):
        fit_T_E_M(Trajectory(traj.t_ns, T), fixes)
    t = traj.t_ns.copy()
    t[5] = t[4]
    with pytest.raises(InputError, match="trajectory: duplicate timestamps at rows 4 and 5"):
        fit_T_E_M(Trajectory(t, traj.T), fixes)


def _write_session(root, traj, fixes):
    from sapling_jax.io import write_gnss_csv, write_trajectory

    write_trajectory(root / "slam_poses.csv", traj, "vilens")
    write_gnss_csv(root / "gnss.csv", fixes)
    return root


def test_georef_stage_writes_epsg_tagged_products(tmp_path):
    import json

    from omegaconf import OmegaConf

    from experiments.georef import run

    traj, fixes, T_E_M = walk(seed=4, noise_m=2.5)
    sess = _write_session(tmp_path / "sessions" / "2026-07", traj.subset(np.arange(0, len(traj), 2)), fixes)
    cfg = OmegaConf.create({"session": str(sess), "epsg": None, "out": str(tmp_path / "out"),
                            "georef": OmegaConf.load("configs/georef/default.yaml")})
    out = tmp_path / "out"
    run(cfg, out)
    summary = json.loads((out / "georef.json").read_text())
    for key in ("epsg", "T_E_M", "rmse_m", "median_m", "n_fixes", "n_inliers", "yaw_deg"):
        assert key in summary
    assert summary["epsg"] == 32630
    np.testing.assert_allclose(np.array(summary["T_E_M"])[:2, 3], T_E_M[:2, 3], atol=1.0)
    gj = json.loads((out / "trajectory_E.geojson").read_text())
    lon, lat, _ = np.array(gj["features"][0]["geometry"]["coordinates"]).T
    assert gj["features"][0]["properties"]["epsg"] == 32630
    # RFC 7946 order is lon, lat: the walk is in Wytham Woods (lon ≈ −1.34, lat ≈ 51.77)
    assert np.all(np.abs(lon - WYTHAM[1]) < 0.01) and np.all(np.abs(lat - WYTHAM[0]) < 0.01)
    rows = (out / "georef_residuals.csv").read_text().splitlines()
    assert len(rows) == 1 + summary["n_fixes"]
    assert (out / "georef.png").stat().st_size > 10_000 and (out / "trajectory_E.csv").is_file()


def test_georef_cli_bad_input_one_line_exit_2_nothing_written(tmp_path):
    import subprocess
    import sys

    traj, fixes, _ = walk(seed=6)
    late = _fixes_like(fixes, fixes.t_ns + np.int64(86_400 * 10**9))
    sess = _write_session(tmp_path / "s1", traj.subset(np.arange(0, len(traj), 4)), late)
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "sapling_jax.cli", "georef", f"session={sess}", f"out={out}"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "gnss.csv" in lines[0] and "do not overlap" in lines[0], p.stderr
    assert not out.exists()  # a folder made for this run is removed with Hydra's log and config in it

    out.mkdir()  # a folder the user already keeps things in stays, with what it held
    (out / "notes.txt").write_text("mine")
    p = subprocess.run([sys.executable, "-m", "sapling_jax.cli", "georef", f"session={sess}", f"out={out}"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and (out / "notes.txt").read_text() == "mine"
    products = [f for f in out.rglob("*") if f.is_file() and ".hydra" not in f.parts and f.suffix != ".log"]
    assert products == [out / "notes.txt"]  # besides Hydra's own job log and .hydra/ config


def test_tiny_world_session_georeferenced_against_truth(tiny_world):
    """The synthetic session's fixes (1.2 m, 20 s-correlated noise, dropouts, outliers) put its SLAM trajectory
    within a few metres of the true one in E — a ~1 min walk averages only ~3 independent GNSS errors."""
    import json

    from sapling_jax.geometry import interpolate_poses
    from sapling_jax.georef import fit_session
    from sapling_jax.io import read_session, read_trajectory

    world = json.loads((tiny_world / "ground_truth" / "world.json").read_text())
    T_E_W = np.asarray(world["T_E_W"])
    for name in world["sessions"]:
        s = read_session(tiny_world / "sessions" / name)
        res = fit_session(s, GeorefConfig())
        assert res.epsg == world["epsg"]
        gt = read_trajectory(tiny_world / "ground_truth" / "trajectories" / f"{name}.tum")
        T_W, _ = interpolate_poses(gt.t_ns, gt.T, s.trajectory.t_ns)
        d = np.linalg.norm((res.trajectory_E.positions - (T_E_W @ T_W)[:, :3, 3])[:, :2], axis=1)
        print(f"tiny {name}: geo-referenced trajectory vs truth in E: rmse {np.sqrt(np.mean(d**2)):.2f} m, "
              f"fix rmse {res.rmse_m:.2f} m, {res.n_inliers}/{res.n_fixes} inliers")
        assert np.sqrt(np.mean(d**2)) < 3.5


def test_nmea_only_session_errors_name_the_nmea_log():
    """A session whose fixes come from an NMEA log (real: a Pixel 6 log) names that log, not a gnss.csv."""
    from sapling_jax.georef import fit_session
    from sapling_jax.io import Session, read_nmea
    from tests.conftest import real_path

    log = real_path("nmea", "pixel6.nmea")
    traj, _, _ = walk(seed=7)  # 2026 stamps: the 2023 log does not overlap them
    session = Session("pixel", log.parent, traj, np.zeros(0, np.int64), [], read_nmea(log))
    with pytest.raises(InputError, match="do not overlap") as err:
        fit_session(session, GeorefConfig())
    assert "pixel6.nmea" in str(err.value) and "gnss.csv" not in str(err.value)
