"""Image names and arrays, calibration.yaml, and a whole session folder in the lab layout."""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.geometry import se3_exp
from sapling_jax.io import (
    CameraModel,
    GnssFixes,
    InputError,
    RigCalibration,
    Trajectory,
    image_name_to_ns,
    ns_to_image_name,
    read_calibration,
    read_image,
    read_image_array,
    read_session,
    scan_file_name,
    scan_name_to_ns,
    session_pose_id,
    write_calibration,
    write_cloud,
    write_gnss_csv,
    write_image,
    write_trajectory,
)
from sapling_jax.io.cloud import Cloud


def test_image_names():
    assert image_name_to_ns("1700000000.000012345.jpg") == 1_700_000_000_000_012_345
    assert ns_to_image_name(1_700_000_000_000_012_345) == "1700000000.000012345.jpg"
    assert ns_to_image_name(5, ".png") == "0.000000005.png"
    assert image_name_to_ns("12.5.png") == 12_500_000_000  # a decimal fraction, right-padded
    for t in (0, 1, 999_999_999, 1_000_000_000, 2**62):
        assert image_name_to_ns(ns_to_image_name(t)) == t
    for bad in ("1700000000.jpg", "17e8.000000001.jpg", "1.0000000001.jpg", "a.b.jpg"):
        with pytest.raises(InputError, match="image name"):
            image_name_to_ns(bad)


def test_scan_names():
    assert scan_file_name(1_700_000_000_000_000_042) == "cloud_1700000000_000000042.pcd"
    assert scan_name_to_ns("cloud_1700000000_000000042.pcd") == 1_700_000_000_000_000_042
    with pytest.raises(InputError):
        scan_name_to_ns("cloud_1700000000_42.pcd")


def test_image_round_trip_and_alpha(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (5, 7, 3)) / 255
    back = read_image(write_image(tmp_path / "a.png", img))
    assert back.dtype == np.float32 and back.shape == (5, 7, 3)
    np.testing.assert_allclose(back, img, atol=1e-7)  # PNG is lossless at 8 bits
    rgba = np.zeros((2, 2, 4))
    rgba[..., 0] = 1.0
    rgba[0, 0, 3], rgba[0, 1, 3], rgba[1, :, 3] = 1.0, 0.0, 0.5
    write_image(tmp_path / "b.png", rgba)
    white = read_image(tmp_path / "b.png", white_background=True)
    np.testing.assert_allclose(white[0, 0], [1, 0, 0])  # opaque red
    np.testing.assert_allclose(white[0, 1], [1, 1, 1])  # transparent → white
    a = 128 / 255
    np.testing.assert_allclose(white[1, 0], [1, 1 - a, 1 - a], atol=1e-6)  # α·red + (1 − α)·white
    np.testing.assert_allclose(read_image(tmp_path / "b.png")[0, 1], [1, 0, 0])  # alpha dropped
    write_image(tmp_path / "g.png", np.full((3, 3), 0.5))
    assert read_image(tmp_path / "g.png").shape == (3, 3, 3)
    with pytest.raises(InputError, match="not found"):
        read_image(tmp_path / "none.png")
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="unreadable"):
        read_image(tmp_path / "bad.png")


def test_label_and_16_bit_images_are_exact(tmp_path):
    label = np.array([[0, 1, 2], [3, 255, 7]], np.uint8)
    np.testing.assert_array_equal(read_image_array(write_image(tmp_path / "l.png", label)), label)
    depth = np.array([[0, 1000, 65535]], np.uint16)
    np.testing.assert_array_equal(read_image_array(write_image(tmp_path / "d.png", depth)), depth)
    with pytest.raises(ValueError):
        write_image(tmp_path / "i.png", np.array([[1, 2]], np.int64))  # ambiguous: labels or 0–1 values?
    with pytest.raises(ValueError):
        write_image(tmp_path / "d.jpg", depth)


def _rig():
    return RigCalibration(
        {"cam0": CameraModel(1440, 1080, 1000.5, 1001.25, 720.1, 539.9, "OPENCV", [-0.1, 0.01, 1e-4, -2e-4]),
         "cam1": CameraModel(1440, 1080, 600.0, 600.0, 720.0, 540.0, "OPENCV_FISHEYE", [0.1, 0.01, 0.001, 1e-4])},
        {"cam0": se3_exp(np.array([0.1, 0, 0.2, 0.1, -1.2, 0.3])),
         "cam1": se3_exp(np.array([-0.1, 0, 0.2, 0, 1.2, 0]))},
        {"device": "frontier"})


def test_calibration_round_trip(tmp_path):
    rig = _rig()
    back = read_calibration(write_calibration(tmp_path / "calibration.yaml", rig))
    assert list(back.cameras) == ["cam0", "cam1"] and back.meta == {"device": "frontier"}
    for k in rig.cameras:
        a, b = rig.cameras[k], back.cameras[k]
        assert (a.width, a.height, a.model, a.fx, a.fy, a.cx, a.cy) == (b.width, b.height, b.model, b.fx, b.fy,
                                                                        b.cx, b.cy)
        np.testing.assert_array_equal(a.dist, b.dist)
        np.testing.assert_array_equal(rig.T_base_cam[k], back.T_base_cam[k])  # YAML floats are repr: exact


CALIB_BAD = {
    "yaml": ("cameras: [", "invalid YAML"),
    "no cameras": ("meta: {}\n", "cameras"),
    "missing key": ("cameras:\n  cam0: {width: 2, height: 2, intrinsics: [1, 1, 1, 1]}\n", "lacks T_base_cam"),
    "model": ("cameras:\n  cam0: {width: 2, height: 2, model: FOO, intrinsics: [1, 1, 1, 1], T_base_cam: "
              "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}\n", "model"),
    "distortion count": ("cameras:\n  cam0: {width: 2, height: 2, model: OPENCV, distortion: [1, 2], "
                         "intrinsics: [1, 1, 1, 1], T_base_cam: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}\n",
                         "distortion"),
    "not rigid": ("cameras:\n  cam0: {width: 2, height: 2, intrinsics: [1, 1, 1, 1], T_base_cam: "
                  "[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}\n", "rigid"),
    "NaN": ("cameras:\n  cam0: {width: 2, height: 2, intrinsics: [.nan, 1, 1, 1], T_base_cam: "
            "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}\n", "finite"),
}


@pytest.mark.parametrize("case", sorted(CALIB_BAD))
def test_calibration_malformed(tmp_path, case):
    text, match = CALIB_BAD[case]
    p = tmp_path / "calibration.yaml"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as e:
        read_calibration(p)
    assert e.value.path == str(p)


def test_read_session(tmp_path):
    root = tmp_path / "sessions" / "2024-07"
    rng = np.random.default_rng(0)
    t = 1_720_000_000_000_000_000 + np.arange(6) * 100_000_000
    traj = Trajectory(t, se3_exp(rng.normal(size=(6, 6))), session_pose_id(1, np.arange(6)))
    write_trajectory(root / "slam_poses.csv", traj, "vilens")
    for ti in t[[4, 0, 2]]:
        write_cloud(root / "individual_clouds" / scan_file_name(ti), Cloud(rng.normal(size=(5, 3))))
    for ti in t[[1, 0]]:
        write_image(root / "images" / "cam0" / ns_to_image_name(ti), np.zeros((2, 2, 3)))
    write_image(root / "images" / "cam1" / ns_to_image_name(t[3]), np.zeros((2, 2, 3)))
    write_gnss_csv(root / "gnss.csv", GnssFixes(t[:3], [51.7] * 3, [-1.2] * 3, [80.0] * 3))
    write_calibration(root / "calibration.yaml", _rig())
    s = read_session(root)
    assert s.name == "2024-07" and s.root == root and s.trajectory.frame == "M_2024-07"
    np.testing.assert_array_equal(s.trajectory.t_ns, t)
    np.testing.assert_array_equal(s.trajectory.ids, 1000 + np.arange(6))
    np.testing.assert_array_equal(s.scan_t_ns, t[[0, 2, 4]])  # sorted by stamp
    assert [p.name for p in s.scan_paths] == [scan_file_name(x) for x in t[[0, 2, 4]]]
    assert sorted(s.images) == ["cam0", "cam1"]
    np.testing.assert_array_equal(s.images["cam0"][0], t[[0, 1]])
    assert s.images["cam0"][1][0].name == ns_to_image_name(t[0])
    np.testing.assert_array_equal(s.gnss.t_ns, t[:3])
    assert list(s.calibration.cameras) == ["cam0", "cam1"] and s.pose_graph is None
    (root / "images" / "cam0" / "junk.jpg").write_bytes(b"")
    with pytest.raises(InputError, match="junk.jpg"):
        read_session(root)


def test_session_minimal_and_missing(tmp_path):
    root = tmp_path / "s"
    write_trajectory(root / "slam_poses.csv", Trajectory([1, 2], np.tile(np.eye(4), (2, 1, 1))), "vilens")
    s = read_session(root)
    assert s.gnss is None and s.calibration is None and s.images == {} and len(s.scan_paths) == 0
    with pytest.raises(InputError, match="slam_poses.csv: file not found"):
        read_session(tmp_path)
    with pytest.raises(InputError, match="session folder not found"):
        read_session(tmp_path / "nope")
