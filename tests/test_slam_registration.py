"""Registration and place descriptors against known answers (lidar_pair's T_target_source, analytic yaw)."""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.geometry import se3_inverse, so3_angle, so3_exp
from sapling_jax.io import read_cloud
from sapling_jax.slam.registration import RegistrationConfig, global_registration, prepare, refine, register
from sapling_jax.slam.scan_context import (
    ScanContextConfig,
    ScanContextDatabase,
    ring_key,
    sc_distance,
    scan_context,
    shift_to_yaw,
)

try:
    from tests.conftest import real_path
except ImportError:
    from conftest import real_path


@pytest.fixture(scope="module")
def lidar_pair():
    d = real_path("lidar_pair")
    return read_cloud(d / "source.ply").xyz, read_cloud(d / "target.ply").xyz, np.loadtxt(d / "T_target_source.txt")


def _err(T, T_true):
    E = se3_inverse(T_true) @ T
    return float(np.linalg.norm(E[:3, 3])), float(np.degrees(so3_angle(E[:3, :3])))


@pytest.mark.real
@pytest.mark.parametrize("method", ["point_to_plane", "gicp"])
def test_lidar_pair_icp_recovers_T_target_source(lidar_pair, method):
    src, tgt, T_true = lidar_pair
    cfg = RegistrationConfig(voxel_m=0.25, max_corr_m=1.0, fine_corr_m=0.25, method=method)
    res = refine(prepare(src, cfg, features=False), prepare(tgt, cfg, features=False), np.eye(4), cfg)
    e_t, e_r = _err(res.T_target_source, T_true)
    print(f"lidar_pair {method} from identity: {e_t * 100:.2f} cm, {e_r:.3f}°, fitness {res.fitness:.3f}, "
          f"rmse {res.rmse_m:.3f} m")
    assert e_t < 0.03 and e_r < 0.3
    assert res.fitness > 0.6 and res.information.shape == (6, 6)


@pytest.mark.real
def test_lidar_pair_global_registration_from_a_far_start(lidar_pair):
    """FPFH + RANSAC finds the pair after the source is moved 8 m and turned 60°: the start ICP cannot use."""
    src, tgt, T_true = lidar_pair
    T_move = np.eye(4)
    T_move[:3, :3] = so3_exp(np.array([0.0, 0.0, np.radians(60)]))
    T_move[:3, 3] = [8.0, -3.0, 0.5]
    moved = src @ T_move[:3, :3].T + T_move[:3, 3]
    T_true_moved = T_true @ se3_inverse(T_move)
    cfg = RegistrationConfig(voxel_m=0.3, max_corr_m=1.0, fine_corr_m=0.25)
    ps, pt = prepare(moved, cfg), prepare(tgt, cfg)
    e_icp, _ = _err(refine(ps, pt, np.eye(4), cfg).T_target_source, T_true_moved)
    glob = global_registration(ps, pt, cfg)
    res = register(ps, pt, cfg, inits=[np.eye(4)], use_global=True, good=lambda r: r.fitness > 0.6)
    e_t, e_r = _err(res.T_target_source, T_true_moved)
    assert e_icp > 1.0  # plain ICP from identity lands elsewhere
    assert glob.stage == "ransac" and e_t < 0.05 and e_r < 0.5


def test_scan_context_yaw_and_distance():
    rng = np.random.default_rng(3)
    cfg = ScanContextConfig(max_range_m=30.0)
    trunks = rng.uniform(-25, 25, (60, 2))
    pts = np.concatenate([np.c_[np.repeat(trunks, 30, 0) + rng.normal(0, 0.1, (1800, 2)), rng.uniform(-1.5, 6, 1800)],
                          np.c_[rng.uniform(-28, 28, (4000, 2)), rng.normal(-1.6, 0.05, 4000)]])
    yaw = np.radians(96.0)  # the query sensor turned +96° (16 sectors)
    R = so3_exp(np.array([0.0, 0.0, yaw]))
    query = pts @ R  # p_query = Rᵀ p_cand
    sc_q, sc_c = scan_context(query, cfg), scan_context(pts, cfg)
    d, shift = sc_distance(sc_q, sc_c)
    assert d < 1e-9 and np.isclose(shift_to_yaw(shift, cfg.sectors), yaw)
    np.testing.assert_allclose(ring_key(sc_q), ring_key(sc_c))
    other = np.concatenate([np.c_[rng.uniform(-25, 25, (1800, 2)), rng.uniform(-1.5, 6, 1800)], pts[1800:]])
    d_other, _ = sc_distance(scan_context(other, cfg), sc_c)
    assert d_other > 0.3
    db = ScanContextDatabase(np.stack([scan_context(other, cfg), sc_c]), cfg)
    assert db.query(sc_q)[0][0] == 1


def test_levelled_scan_context_matches_opposite_headings_of_a_pitched_device():
    """Same place walked in opposite directions with the device pitched 12°: in the base frames the heights
    differ by ±r·sin 12°, after levelling by the SLAM roll/pitch the descriptors match and the yaw start
    gives the true ``R_t_s`` (to a sector)."""
    from sapling_jax.geometry import make_T
    from sapling_jax.slam.loops import Loop, yaw_start
    from sapling_jax.slam.scan_context import levelling

    rng = np.random.default_rng(4)
    cfg = ScanContextConfig(max_range_m=30.0)
    trunks = rng.uniform(-25, 25, (60, 2))
    pts_W = np.concatenate([np.c_[np.repeat(trunks, 30, 0), rng.uniform(0.0, 8, 1800)],
                            np.c_[rng.uniform(-28, 28, (4000, 2)), rng.normal(0.0, 0.05, 4000)]])
    pitch = np.radians(12.0)

    def pose(yaw):
        return make_T(so3_exp(np.array([0.0, 0.0, yaw])) @ so3_exp(np.array([0.0, pitch, 0.0])), np.r_[0.3, -0.2, 1.4])

    T_t, T_s = pose(np.radians(20.0)), pose(np.radians(200.0))
    scans = [(pts_W - T[:3, 3]) @ T[:3, :3] for T in (T_t, T_s)]  # p_base = Rᵀ (p_W − t)
    raw = sc_distance(scan_context(scans[1], cfg), scan_context(scans[0], cfg))[0]
    lev = [scan_context(p @ levelling(T)[:3, :3].T, cfg) for p, T in zip(scans, (T_t, T_s), strict=True)]
    d, shift = sc_distance(lev[1], lev[0])
    assert d < 0.05 < raw
    T_local = np.stack([T_t, T_s])
    R0 = yaw_start(Loop(1, 0, d, shift_to_yaw(shift, cfg.sectors)), T_local)[:3, :3]
    R_true = T_t[:3, :3].T @ T_s[:3, :3]
    assert np.degrees(so3_angle(R0.T @ R_true)) <= 360 / cfg.sectors / 2 + 1e-6
