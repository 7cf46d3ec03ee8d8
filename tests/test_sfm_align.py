"""Loose coupling maths: SLAM camera poses at image stamps, robust Sim(3), pose/point transfer.

Checked against analytic constructions and evo's ``umeyama_alignment``; no COLMAP here (fast).
"""

from __future__ import annotations

import numpy as np
import pytest
from evo.core.geometry import umeyama_alignment
from scipy.spatial.transform import Rotation

from sapling_jax.geometry import DegenerateError, make_T
from sapling_jax.io.cameras import CameraModel
from sapling_jax.io.trajectory import Trajectory
from sapling_jax.sfm import align_to_slam, apply_to_poses, rotation_errors_deg, scene_extent, slam_camera_poses
from sapling_jax.sfm.dome import dome_centre, in_view, object_aabb


def _dome_poses(n: int, rng: np.random.Generator, radius: float = 1.5) -> np.ndarray:
    """Cameras on a ring around the origin at varying height, looking at it (OpenCV T_M_cam)."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c = np.stack([radius * np.cos(a), radius * np.sin(a), 0.6 + 0.3 * np.sin(3 * a)], axis=1)
    T = np.zeros((n, 4, 4))
    for i, ci in enumerate(c):
        z = -ci / np.linalg.norm(ci)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        T[i] = make_T(np.stack([x, np.cross(z, x), z], axis=1), ci)
    return T


def _sim3(s, R, t):
    S = np.eye(4)
    S[:3, :3] = s * R
    S[:3, 3] = t
    return S


@pytest.mark.parametrize("origin", [(0.0, 0.0, 0.0), (614_668.9, 5_737_131.1, 120.0)])  # local, UTM-sized map
def test_align_recovers_sim3_and_rejects_outliers_like_evo(origin):
    rng = np.random.default_rng(0)
    T_M_cam = _dome_poses(40, rng)
    T_M_cam[:, :3, 3] += origin
    s, R, t = 0.37, Rotation.from_rotvec([0.3, -1.1, 0.5]).as_matrix(), np.array([4.0, -2.0, 7.0])
    S_M_F = _sim3(s, R, t)
    S_F_M = np.linalg.inv(S_M_F)
    # SfM frame F poses: rotation R^T R_M_cam, centre S_F_M c^M (+ 1 mm SfM noise)
    T_F_cam = T_M_cam.copy()
    T_F_cam[:, :3, :3] = R.T @ T_M_cam[:, :3, :3]
    T_F_cam[:, :3, 3] = T_M_cam[:, :3, 3] @ S_F_M[:3, :3].T + S_F_M[:3, 3]
    noisy_M = T_M_cam.copy()
    noisy_M[:, :3, 3] += rng.normal(0, 0.003, (40, 3))  # SLAM noise, metres
    bad = np.array([3, 17, 29])
    noisy_M[bad, :3, 3] += np.array([0.5, -0.8, 0.6])  # three gross SLAM association errors

    al = align_to_slam(T_F_cam, noisy_M, threshold_m=0.05, seed=1)
    assert al.n_inliers == 37 and not al.inliers[bad].any()
    good = np.setdiff1d(np.arange(40), bad)
    r_evo, t_evo, c_evo = umeyama_alignment(T_F_cam[good, :3, 3].T, noisy_M[good, :3, 3].T, with_scale=True)
    np.testing.assert_allclose(al.S_M_F, _sim3(c_evo, r_evo, t_evo), rtol=1e-9, atol=1e-6)
    assert abs(al.scale / s - 1) < 2e-3
    assert 0.002 < al.rmse_m < 0.008  # ≈ √3 · 3 mm of injected noise, minus the fitted dof

    T_back = apply_to_poses(al.S_M_F, T_F_cam)
    np.testing.assert_allclose(np.linalg.det(T_back[:, :3, :3]), 1.0, atol=1e-12)  # rigid again
    assert rotation_errors_deg(T_back, T_M_cam).max() < 0.2
    assert np.linalg.norm(T_back[:, :3, 3] - T_M_cam[:, :3, 3], axis=1).max() < 0.01


def test_relative_threshold_for_a_reference_of_unknown_scale():
    rng = np.random.default_rng(2)
    T_M_cam = _dome_poses(20, rng)
    T_ref = T_M_cam.copy()
    T_ref[:, :3, 3] *= 1000.0  # same capture in millimetres
    al = align_to_slam(T_M_cam, T_ref, threshold_m=None, threshold_rel=0.01, mad_k=None)
    assert al.threshold_m == pytest.approx(0.01 * scene_extent(T_ref[:, :3, 3]))
    assert al.scale == pytest.approx(1000.0, rel=1e-9) and al.n_inliers == 20


def test_collinear_centres_are_degenerate():
    rng = np.random.default_rng(3)
    T = np.tile(np.eye(4), (12, 1, 1))
    T[:, :3, 3] = np.linspace(0, 1, 12)[:, None] * np.array([1.0, 2.0, 0.0]) + rng.normal(0, 1e-4, (12, 3))
    with pytest.raises(DegenerateError, match="collinear"):
        align_to_slam(T, T, threshold_m=0.1)
    with pytest.raises(DegenerateError):
        align_to_slam(T[:2], T[:2])


def test_slam_camera_poses_interpolate_and_respect_the_gap():
    # base moves at 1 m/s along x and yaws at 0.5 rad/s; poses every 0.1 s, with a 1 s hole after t=2 s
    t_s = np.r_[np.arange(0, 2.05, 0.1), np.arange(3.0, 4.05, 0.1)]
    t_ns = np.round(t_s * 1e9).astype(np.int64)
    yaw = 0.5 * t_s
    T_M_base = make_T(Rotation.from_euler("z", yaw[:, None]).as_matrix(), np.stack([t_s, 0 * t_s, 0 * t_s], 1))
    T_base_cam = make_T(Rotation.from_euler("xyz", [-90, 0, -90], degrees=True).as_matrix(), [0.2, 0.0, 0.5])
    traj = Trajectory(t_ns, T_M_base, frame="M1")
    q = np.array([1_234_567_891, 2_500_000_000, 3_050_000_000, 5_000_000_000, 0], dtype=np.int64)
    T_M_cam, valid = slam_camera_poses(traj, T_base_cam, q, max_gap_ns=250_000_000)
    np.testing.assert_array_equal(valid, [True, False, True, False, True])
    qs = q[valid] * 1e-9
    R_truth = Rotation.from_euler("z", 0.5 * qs[:, None]).as_matrix()
    truth = make_T(R_truth, np.stack([qs, 0 * qs, 0 * qs], 1)) @ T_base_cam
    np.testing.assert_allclose(T_M_cam[valid], truth, atol=1e-9)
    assert np.isnan(T_M_cam[~valid]).all()


def test_object_aabb_holds_the_object_inside_the_ring():
    rng = np.random.default_rng(4)
    T_M_cam = _dome_poses(30, rng)
    cams = [CameraModel(64, 48, 32.0, 32.0, 31.5, 23.5)] * 30
    sapling = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 1.0], (500, 3))
    far = rng.uniform(-6, 6, (100, 3)) * np.array([1, 1, 0]) + np.array([0, 0, -0.1])
    far = far[np.linalg.norm(far[:, :2], axis=1) > 2.5]
    box = object_aabb(np.r_[sapling, far], T_M_cam, cams, margin=0.05)
    assert np.all(box[0] < [-0.15, -0.15, 0.05]) and np.all(box[1] > [0.15, 0.15, 0.95])
    assert np.all(box[0] > [-1.2, -1.2, -0.1]) and np.all(box[1] < [1.2, 1.2, 2.0])


def test_object_aabb_keeps_the_crown_that_sfm_barely_triangulated():
    """As in a real dome (the demo world's): cameras 1.0–1.9 m above the ground on a 1.2 m ring aimed at the
    sapling's middle; nine in ten sparse points inside the ring are ground and the crown of the 1.3 m sapling
    has a handful — the box still holds the whole sapling (the frusta see it) and stays near it."""
    rng = np.random.default_rng(6)
    a = np.linspace(0, 6 * np.pi, 36, endpoint=False)
    c = np.stack([1.2 * np.cos(a), 1.2 * np.sin(a), np.repeat([1.0, 1.45, 1.9], 12)], axis=1)
    T_M_cam = np.zeros((36, 4, 4))
    for i, ci in enumerate(c):
        z = (np.array([0.0, 0.0, 0.6]) - ci) / np.linalg.norm(np.array([0.0, 0.0, 0.6]) - ci)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        T_M_cam[i] = make_T(np.stack([x, np.cross(z, x), z], axis=1), ci)
    cams = [CameraModel(192, 144, 96.0, 96.0, 95.5, 71.5)] * 36  # the demo camera: 90 deg horizontal FOV
    ground = np.c_[rng.uniform(-0.9, 0.9, (900, 2)), rng.normal(0.0, 0.005, 900)]
    stem = np.c_[rng.normal(0, 0.01, (60, 2)), rng.uniform(0.0, 0.6, 60)]
    crown = np.c_[rng.uniform(-0.25, 0.25, (8, 2)), rng.uniform(0.6, 1.3, 8)]  # true top z = 1.3
    pts = np.r_[ground, stem, crown]
    box = object_aabb(pts, T_M_cam, cams, margin=0.05)
    assert np.percentile(pts[:, 2], 98) < 0.7  # where the sparse points' percentiles alone would cut
    assert box[0, 2] < 0.0 and box[1, 2] > 1.3
    assert box[1, 2] < 1.3 + 1.2  # not taller than the sapling plus one ring radius
    assert np.all(box[0, :2] > -1.0) and np.all(box[1, :2] < 1.0)


def test_object_aabb_without_points_spans_the_visible_column():
    rng = np.random.default_rng(7)
    T_M_cam = _dome_poses(24, rng)
    cams = [CameraModel(64, 48, 32.0, 32.0, 31.5, 23.5)] * 24
    box = object_aabb(np.zeros((0, 3)), T_M_cam, cams, margin=0.0)
    assert box[0, 2] <= 0.0 <= box[1, 2]  # the cameras look at the origin
    np.testing.assert_allclose(box[1, :2], 0.75 * 1.5, atol=0.05)
    np.testing.assert_allclose(box[0, :2], -0.75 * 1.5, atol=0.05)


def test_dome_centre_and_view_filter_with_side_cameras():
    """Front cameras look at the sapling, side cameras along the ring: the centre is the front rays' meet."""
    rng = np.random.default_rng(5)
    front = _dome_poses(24, rng)
    front[:, :3, 3] += [10.0, 20.0, 0.5]  # sapling centre at (10, 20, 0.5)
    yaw90 = make_T(Rotation.from_rotvec([0, np.pi / 2, 0]).as_matrix(), np.zeros(3))  # about the camera y axis
    side = np.concatenate([front @ yaw90, front @ np.linalg.inv(yaw90)])
    centre = dome_centre(np.concatenate([front, side]))
    np.testing.assert_allclose(centre, [10.0, 20.0, 0.5], atol=0.02)
    cam = CameraModel(64, 48, 32.0, 32.0, 31.5, 23.5)
    sees = in_view(np.concatenate([front, side]), [cam] * 72, centre)
    assert sees[:24].all() and not sees[24:].any()


def test_reference_frames_are_the_slam_poses_of_the_kept_images():
    """``transforms_slam.json`` (y_k of the joint coupling) holds each kept image at its SLAM pose, absolute
    coordinates preserved through the frames' offset; images without a SLAM pose are left out."""
    from sapling_jax.io import Cloud, Frames
    from sapling_jax.sfm.pipeline import SfmResult

    rng = np.random.default_rng(8)
    T_slam = _dome_poses(5, rng)
    T_slam[:, :3, 3] += [600000.0, 5700000.0, 100.0]  # UTM-sized: the offset must carry it
    T_slam[3] = np.nan  # no SLAM pose within the gap
    cam = CameraModel(64, 48, 32.0, 32.0, 31.5, 23.5)
    offset = np.array([600000.0, 5700000.0, 100.0])
    T_local = _dome_poses(5, rng)  # the aligned SfM poses: anything
    frames = Frames([f"{i}.jpg" for i in range(5)], [cam] * 5, T_local, np.arange(5, dtype=np.int64), offset, "M1")
    res = SfmResult(frames, np.eye(4), Cloud(np.zeros((0, 3))), T_slam, np.ones(5, bool), {})
    ref = res.reference_frames()
    assert [str(p) for p in ref.image_paths] == ["0.jpg", "1.jpg", "2.jpg", "4.jpg"]
    T_abs = ref.T_frame_cam.copy()
    T_abs[:, :3, 3] += ref.offset
    np.testing.assert_allclose(T_abs, T_slam[[0, 1, 2, 4]], atol=1e-9)


def test_mad_tightened_threshold_rejects_near_misses_the_fixed_one_keeps():
    # 40 SLAM centres with 1 cm noise; four wrong registrations 6–8 cm off, inside the fixed 0.1 m threshold
    rng = np.random.default_rng(7)
    T_M = _dome_poses(40, rng, radius=1.2)
    S_true = _sim3(0.25, Rotation.from_euler("xyz", [0.3, -0.2, 1.1]).as_matrix(), [3.0, -1.0, 0.5])
    T_F = T_M.copy()
    T_F[:, :3, 3] = (T_M[:, :3, 3] - S_true[:3, 3]) @ S_true[:3, :3] / 0.25**2  # inverse Sim(3) of the centres
    noisy = T_M.copy()
    noisy[:, :3, 3] += rng.normal(0, 0.01 / np.sqrt(3), (40, 3))
    wrong = [3, 11, 22, 35]
    d = rng.normal(size=(4, 3))
    noisy[wrong, :3, 3] += 0.07 * d / np.linalg.norm(d, axis=1, keepdims=True)
    fixed = align_to_slam(T_F, noisy, threshold_m=0.1, mad_k=None)
    tight = align_to_slam(T_F, noisy, threshold_m=0.1, mad_k=3.0)
    assert fixed.inliers[wrong].all() and fixed.threshold_m == 0.1
    assert not tight.inliers[wrong].any() and tight.inliers.sum() >= 34
    # residual norms of 1 cm RMS noise have a median ≈ 0.9 cm: 3 × 1.4826 × median ≈ 4 cm
    assert 0.03 < tight.threshold_m < 0.05
    assert abs(tight.scale / 0.25 - 1) < abs(fixed.scale / 0.25 - 1) + 1e-4
