"""Metric odometry: scan-to-scan ICP removes a simulated SLAM scale error and yaw bias (procedural forest, truth)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from sapling_jax.geometry import make_T, se3_exp, se3_inverse, so3_angle, so3_exp
from sapling_jax.slam.odometry import MetricOdometryConfig, calibrate, register_step, session_steps


def _forest(rng: np.random.Generator, size: float = 40.0) -> np.ndarray:
    pts = []
    for x, y in rng.uniform(0, size, (60, 2)):
        a, r = rng.uniform(0, 2 * np.pi, 300), rng.uniform(0.1, 0.35)
        pts.append(np.c_[x + r * np.cos(a), y + r * np.sin(a), rng.uniform(0, 6, 300)])
    g = np.mgrid[0:size:0.25, 0:size:0.25].reshape(2, -1).T
    pts.append(np.c_[g, 0.3 * np.sin(g[:, 0] / 5) * np.cos(g[:, 1] / 7)])
    return np.concatenate(pts)


def _walk(n: int = 14, step: float = 2.0) -> np.ndarray:
    """A row along x, a 90° turn, a short leg along y (base 1.3 m above ground)."""
    T, yaw, p = [], 0.0, np.array([8.0, 10.0, 1.3])
    for i in range(n):
        T.append(make_T(so3_exp(np.array([0.0, 0.0, yaw])), p.copy()))
        if i == n // 2:
            yaw += np.pi / 2
        p = p + step * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    return np.stack(T)


def _drifted(T_W: np.ndarray, scale: float, yaw_deg_per_m: float) -> np.ndarray:
    """SLAM-like odometry: every true step's translation scaled, a yaw bias per metre, composed."""
    out = [T_W[0]]
    for a, b in zip(T_W[:-1], T_W[1:], strict=True):
        step = se3_inverse(a) @ b
        step[:3, 3] *= scale
        yaw = np.radians(yaw_deg_per_m) * np.linalg.norm(step[:3, 3])
        out.append(out[-1] @ step @ make_T(so3_exp(np.array([0.0, 0.0, yaw])), np.zeros(3)))
    return np.stack(out)


def _scans(world: np.ndarray, T_W: np.ndarray, seed: int = 0):
    tree = cKDTree(world[:, :2])

    def scan(i: int) -> np.ndarray:
        rng = np.random.default_rng([seed, i])
        p = world[tree.query_ball_point(T_W[i, :2, 3], 20.0)]
        p = p[rng.random(len(p)) < 0.6]  # each scan samples the surfaces anew
        T = se3_inverse(T_W[i])
        return p @ T[:3, :3].T + T[:3, 3] + rng.normal(0, 0.01, p.shape)

    return scan


def _compose(T0: np.ndarray, steps) -> np.ndarray:
    out = [T0]
    for st in steps:
        out.append(out[-1] @ st.T_i_j)
    return np.stack(out)


def test_icp_steps_remove_a_scale_error_and_yaw_bias():
    rng = np.random.default_rng(0)
    T_W = _walk()
    T_slam = _drifted(T_W, 1.02, 0.3)  # 2 % scale, 0.3°/m yaw: ~0.6 m / 8° off after 26 m
    steps = session_steps(T_slam, _scans(_forest(rng), T_W), MetricOdometryConfig())
    assert len(steps) == len(T_W) - 1 and all(st.ok for st in steps), [st.reason for st in steps]
    true = np.stack([se3_inverse(a) @ b for a, b in zip(T_W[:-1], T_W[1:], strict=True)])
    ratio = np.array([np.linalg.norm(st.T_i_j[:3, 3]) for st in steps]) / np.linalg.norm(true[:, :3, 3], axis=1)
    assert np.abs(ratio - 1).mean() < 0.002 and np.abs(ratio - 1).max() < 0.008  # SLAM: 0.02 each
    dyaw = [np.degrees(so3_angle(t[:3, :3].T @ st.T_i_j[:3, :3])) for t, st in zip(true, steps, strict=True)]
    assert max(dyaw) < 0.05  # SLAM: 0.6° per step
    end_icp = np.linalg.norm(_compose(T_W[0], steps)[-1, :3, 3] - T_W[-1, :3, 3])
    end_slam = np.linalg.norm(T_slam[-1, :3, 3] - T_W[-1, :3, 3])
    assert end_slam > 0.5 and end_icp < 0.03, (end_slam, end_icp)
    for st in steps:  # the information is open3d's ICP one: symmetric positive definite, (R, t) order
        assert np.allclose(st.information, st.information.T) and np.linalg.eigvalsh(st.information).min() > 0


def test_calibration_recovers_the_scale_error_and_yaw_bias_of_a_noisy_slam():
    """``calibrate``: the bias fitted to every ICP step, applied to the SLAM steps (which keep their random walk)."""
    rng = np.random.default_rng(3)
    T_W = _walk(16)
    T_slam = _drifted(T_W, 1.015, 0.2)
    T_slam = T_slam @ se3_exp(np.c_[rng.normal(0, 0.004, (16, 3)), rng.normal(0, 0.0005, (16, 3))])  # jitter
    steps = session_steps(T_slam, _scans(_forest(rng), T_W, seed=3), MetricOdometryConfig())
    T_s = se3_inverse(T_slam[:-1]) @ T_slam[1:]
    T_c, cal = calibrate(T_s, steps)
    assert abs(cal.scale - 0.015) < 0.002 and cal.applied[0]  # ΔT̃ = ΔT · Exp(s t, ·): s = +1.5 %
    assert abs(np.degrees(cal.rot_rate[2]) - 0.2) < 0.03 and cal.applied[3]
    end = [np.linalg.norm(_compose(T_W[0], [type(steps[0])(0, T, None, 0, 0, True, "")
                                          for T in X])[-1, :3, 3] - T_W[-1, :3, 3]) for X in (T_s, T_c)]
    assert end[0] > 0.4 and end[1] < 0.08, end  # the jitter it keeps: 4 mm / 0.03° per pose
    # an unbiased SLAM: nothing significant, nothing changed
    T_fair = T_W @ se3_exp(np.c_[rng.normal(0, 0.004, (16, 3)), rng.normal(0, 0.0005, (16, 3))])
    steps = session_steps(T_fair, _scans(_forest(rng), T_W, seed=4), MetricOdometryConfig())
    T_f = se3_inverse(T_fair[:-1]) @ T_fair[1:]
    T_c, cal = calibrate(T_f, steps)
    assert not cal.applied.any() and np.allclose(T_c, T_f), cal.summary()


def test_a_failed_registration_keeps_the_slam_step():
    rng = np.random.default_rng(1)
    T_W = _walk(3)
    scan = _scans(_forest(rng), T_W)
    T_slam = se3_inverse(T_W[0]) @ T_W[1]
    noise = np.random.default_rng(2).uniform(-20, 20, (5000, 3))  # no surface in common with scan 0
    st = register_step(scan(0), noise, T_slam, MetricOdometryConfig())
    assert not st.ok and st.information is None and np.array_equal(st.T_i_j, T_slam), st.reason
    far = register_step(scan(0), scan(1) + [0.0, 0.0, 50.0], T_slam, MetricOdometryConfig())  # all beyond range
    assert not far.ok and "within range" in far.reason
