"""Trajectory files: VILENS CSV, TUM, KITTI — round trips, quaternion orders, evo as the oracle on real files."""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.geometry import R_to_quat_wxyz, se3_exp
from sapling_jax.io import (
    InputError,
    Trajectory,
    read_kitti,
    read_stamps,
    read_trajectory,
    seconds_text_to_ns,
    session_pose_id,
    split_pose_id,
    write_trajectory,
)

try:
    from tests.conftest import real_path
except ImportError:
    from conftest import real_path

RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90° about z
S = np.sqrt(0.5)


def _traj(n=20, seed=0, t0=1_700_000_000_000_000_000):
    rng = np.random.default_rng(seed)
    T = se3_exp(rng.normal(size=(n, 6)) * [30, 30, 3, 1, 1, 3])
    T[:, :3, 3] += [600_000.0, 5_700_000.0, 80.0]  # UTM-sized: float64 must keep every digit
    t = t0 + np.cumsum(rng.integers(1, 10**9, n))
    return Trajectory(t, T, session_pose_id(2, np.arange(n)))


@pytest.mark.parametrize("fmt", ["vilens", "tum", "kitti"])
def test_round_trip_is_lossless(tmp_path, fmt):
    traj = _traj()
    p = write_trajectory(tmp_path / f"poses.{fmt}", traj, fmt)
    back = read_trajectory(p)  # format inferred from the rows
    assert back.meta["format"] == fmt
    np.testing.assert_allclose(back.T, traj.T, rtol=0, atol=1e-12 * 6e6)
    if fmt != "kitti":
        np.testing.assert_array_equal(back.t_ns, traj.t_ns)  # exact to the nanosecond
    if fmt == "vilens":
        np.testing.assert_array_equal(back.ids, traj.ids)


def test_vilens_columns_quaternion_order_and_unpadded_nsec(tmp_path):
    p = tmp_path / "slam_poses.csv"
    p.write_text("# counter, sec, nsec, x, y, z, qx, qy, qz, qw\n"
                 f"1000, 1700000000, 5, 1.5, -2, 3, 0, 0, {S}, {S}\n"
                 "1001, 1700000000, 050000000, 0, 0, 0, 0, 0, 0, 1\n")
    traj = read_trajectory(p)
    assert traj.meta["format"] == "vilens"
    np.testing.assert_array_equal(traj.t_ns, [1_700_000_000_000_000_005, 1_700_000_000_050_000_000])
    np.testing.assert_allclose(traj.T[0, :3, :3], RZ90, atol=1e-12)  # qx qy qz qw, not w first
    np.testing.assert_allclose(traj.T[0, :3, 3], [1.5, -2, 3])
    np.testing.assert_array_equal(split_pose_id(traj.ids)[0], [1, 1])
    np.testing.assert_array_equal(split_pose_id(traj.ids)[1], [0, 1])


def test_tum_quaternion_order_and_exact_stamp(tmp_path):
    p = tmp_path / "t.tum"
    p.write_text(f"1305031102.160407 1 2 3 0 0 {S} {S}\n1.205e+09 0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="not strictly increasing"):
        read_trajectory(p)
    p.write_text(f"1305031102.160407 1 2 3 0 0 {S} {S}\n1305031102.999999999 0 0 0 0 0 0 1\n")
    traj = read_trajectory(p)
    np.testing.assert_array_equal(traj.t_ns, [1305031102160407000, 1305031102999999999])
    np.testing.assert_allclose(traj.T[0, :3, :3], RZ90, atol=1e-12)
    assert seconds_text_to_ns("1.706282470098386526e+09") == 1706282470098386526


def test_session_ids():
    np.testing.assert_array_equal(session_pose_id(3, [0, 7, 999]), [3000, 3007, 3999])
    with pytest.raises(ValueError):
        session_pose_id(1, 1000)


# --- real files: poses equal to evo's own readers ----------------------------------------------------------

@pytest.fixture
def evo_fi():
    return pytest.importorskip("evo.tools.file_interface", reason="evo is the test oracle (dev extra)")


@pytest.mark.real
@pytest.mark.parametrize("name", ["freiburg1_xyz-groundtruth.txt", "freiburg1_xyz-rgbdslam.txt",
                                  "freiburg1_xyz-ORB_kf_mono.txt", "georeferenced.tum"])
def test_tum_matches_evo(evo_fi, name):
    path = real_path("evo_testdata", name)
    ours = read_trajectory(path)
    ref = evo_fi.read_tum_trajectory_file(str(path))
    assert ours.meta["format"] == "tum" and len(ours) == ref.num_poses
    np.testing.assert_allclose(ours.T, np.asarray(ref.poses_se3), rtol=0, atol=1e-9 * max(1, np.abs(ours.T).max()))
    np.testing.assert_allclose(ours.t_ns * 1e-9, ref.timestamps, rtol=0, atol=1e-6)
    # evo's API order is w x y z (the file's is x y z w): same rotation, up to the sign of q
    q_ref = ref.orientations_quat_wxyz / np.linalg.norm(ref.orientations_quat_wxyz, axis=1, keepdims=True)
    q_ours = R_to_quat_wxyz(ours.T[:, :3, :3])
    np.testing.assert_allclose(np.abs(np.sum(q_ref * q_ours, axis=1)), 1.0, atol=1e-9)


@pytest.mark.real
@pytest.mark.parametrize("name", ["KITTI_00_gt.txt", "KITTI_00_ORB.txt"])
def test_kitti_matches_evo(evo_fi, name):
    path = real_path("evo_testdata", name)
    ours = read_trajectory(path)
    ref = evo_fi.read_kitti_poses_file(str(path))
    assert ours.meta["format"] == "kitti" and len(ours) == ref.num_poses
    np.testing.assert_allclose(ours.T, np.asarray(ref.poses_se3), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ours.t_ns, np.arange(len(ours)))


@pytest.mark.real
def test_real_kitti_with_times_file(evo_fi):
    root = real_path("lidar_seq_hku_mb")
    t_ns = read_stamps(root / "times.txt")
    first = (root / "times.txt").read_text().split()[0]  # "19.299742094999999": more digits than 1 ns
    assert t_ns[0] == 19_299_742_095 and first.startswith("19.299742094")
    traj = read_kitti(root / "odom_poses.txt", t_ns=t_ns)
    assert len(traj) == len(list((root / "Scans").glob("*.pcd"))) == 457
    ref = evo_fi.read_kitti_poses_file(str(root / "optimized_poses.txt"))
    np.testing.assert_allclose(read_kitti(root / "optimized_poses.txt", t_ns=t_ns).T, ref.poses_se3, atol=1e-12)


@pytest.mark.real
def test_real_tum_round_trip_keeps_evo_poses(evo_fi, tmp_path):
    path = real_path("evo_testdata", "georeferenced.tum")
    ours = read_trajectory(path)
    write_trajectory(tmp_path / "g.tum", ours, "tum")
    ref = evo_fi.read_tum_trajectory_file(str(tmp_path / "g.tum"))
    np.testing.assert_allclose(np.asarray(ref.poses_se3), ours.T, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(read_trajectory(tmp_path / "g.tum").t_ns, ours.t_ns)


# --- malformed input -----------------------------------------------------------------------------------------

BAD = {
    "truncated row": ("t.tum", "1.0 1 2 3 0 0 0 1\n2.0 1 2 3 0 0\n", 2),
    "NaN": ("t.tum", "1.0 1 2 3 0 0 0 1\n2.0 nan 2 3 0 0 0 1\n", 2),
    "zero quaternion": ("t.tum", "1.0 1 2 3 0 0 0 0\n", 1),
    "bad stamp": ("t.tum", "1.0 1 2 3 0 0 0 1\n1.x 1 2 3 0 0 0 1\n", 2),
    "kitti columns": ("k.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n", 2),
    "kitti not a rotation": ("k.txt", "2 0 0 0 0 1 0 0 0 0 1 0\n", 1),
    "vilens columns": ("p.csv", "# counter, sec, nsec, x, y, z, qx, qy, qz, qw\n0, 1, 2, 0, 0, 0, 0, 0, 0, 1\n"
                                "1, 1, 3, 0, 0, 0, 0, 0, 1\n", 3),
    "vilens nsec range": ("p.csv", "0, 1, 1000000000, 0, 0, 0, 0, 0, 0, 1\n", 1),
    "vilens float sec": ("p.csv", "0, 1.5, 0, 0, 0, 0, 0, 0, 0, 1\n", 1),
    "vilens inf": ("p.csv", "0, 1, 0, inf, 0, 0, 0, 0, 0, 1\n", 1),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_names_file_and_line(tmp_path, case):
    name, text, line = BAD[case]
    p = tmp_path / name
    p.write_text(text)
    fmt = {"t.tum": "tum", "k.txt": "kitti", "p.csv": "vilens"}[name]
    with pytest.raises(InputError) as e:
        read_trajectory(p, fmt)
    assert e.value.line == line and e.value.path == str(p)
    assert str(e.value).startswith(f"{p}:{line}: ")


def test_missing_file_and_unknown_format(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        read_trajectory(tmp_path / "nope.tum")
    (tmp_path / "x.txt").write_text("1 2 3 4 5\n")
    with pytest.raises(InputError, match="5 columns"):
        read_trajectory(tmp_path / "x.txt")


# --- end to end: files read by us, ATE by sapling_jax.eval, against evo's numbers -----------------------------

@pytest.mark.real
def test_kitti_ate_equals_evos_stored_result(tmp_path):
    import json
    import zipfile

    tm = pytest.importorskip("sapling_jax.eval.trajectory_metrics")
    est = read_trajectory(real_path("evo_testdata", "KITTI_00_ORB.txt"))
    ref = read_trajectory(real_path("evo_testdata", "KITTI_00_gt.txt"))
    with zipfile.ZipFile(real_path("evo_testdata", "orb_ape.zip")) as z:  # evo_ape … --align, saved by evo
        stats = json.loads(z.read("stats.json"))
        assert "SE(3) Umeyama" in json.loads(z.read("info.json"))["title"]
    res = tm.ate(est, ref, align="se3", max_dt_s=None)
    for k in ("rmse", "mean", "median", "max", "min"):
        assert res[f"{k}_m"] == pytest.approx(stats[k], abs=1e-6)


@pytest.mark.real
@pytest.mark.parametrize("est_name", ["freiburg1_xyz-rgbdslam.txt", "freiburg1_xyz-ORB_kf_mono.txt"])
@pytest.mark.parametrize("align", ["se3", "sim3"])
def test_tum_ate_equals_evo(evo_fi, est_name, align):
    tm = pytest.importorskip("sapling_jax.eval.trajectory_metrics")
    from evo.core import metrics, sync

    est_path, ref_path = real_path("evo_testdata", est_name), real_path("evo_testdata", "freiburg1_xyz-groundtruth.txt")
    ref_evo, est_evo = sync.associate_trajectories(evo_fi.read_tum_trajectory_file(str(ref_path)),
                                                   evo_fi.read_tum_trajectory_file(str(est_path)), max_diff=0.01)
    est_evo.align(ref_evo, correct_scale=align == "sim3")
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref_evo, est_evo))
    res = tm.ate(read_trajectory(est_path), read_trajectory(ref_path), align=align, max_dt_s=0.01)
    assert res["n_matched"] == ref_evo.num_poses
    assert res["rmse_m"] == pytest.approx(ape.get_statistic(metrics.StatisticsType.rmse), abs=1e-6)
