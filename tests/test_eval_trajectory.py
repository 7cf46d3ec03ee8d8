"""ATE / RPE / stamp association against evo (the reference) on real TUM and KITTI data, plus analytic cases."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from sapling_jax.eval import align_trajectory, associate_stamps, ate, rpe
from sapling_jax.geometry import make_T, sim3_matrix
from sapling_jax.io.trajectory import Trajectory

try:
    from tests.conftest import real_path
except ImportError:
    from conftest import real_path

evo_sync = pytest.importorskip("evo.core.sync", reason="evo is the test oracle (dev extra)")
from evo.core import metrics  # noqa: E402
from evo.tools import file_interface  # noqa: E402

TUM_REF = "freiburg1_xyz-groundtruth.txt"
TUM_EST = ["freiburg1_xyz-rgbdslam.txt", "freiburg1_xyz-ORB_kf_mono.txt"]


def _load_evo(name):
    p = real_path("evo_testdata", name)
    if name.startswith("KITTI"):
        return file_interface.read_kitti_poses_file(p)
    return file_interface.read_tum_trajectory_file(p)


def _ours(evo_traj) -> Trajectory:
    """Our container from evo's arrays (stamps: float seconds → int64 ns; KITTI: frame index)."""
    if hasattr(evo_traj, "timestamps"):
        t_ns = np.round(evo_traj.timestamps * 1e9).astype(np.int64)
    else:
        t_ns = np.arange(evo_traj.num_poses)
    return Trajectory(t_ns, np.array(evo_traj.poses_se3))


def _evo_ape(ref, est, align):
    """evo's APE (translation part) after ``PoseTrajectory3D.align``; returns (stats, (R, t, s), n)."""
    if hasattr(ref, "timestamps"):
        ref, est = evo_sync.associate_trajectories(ref, est, max_diff=0.01)
    est = copy.deepcopy(est)
    fit = (np.eye(3), np.zeros(3), 1.0)
    if align != "none":
        fit = est.align(ref, correct_scale=align == "sim3")
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return ape.get_all_statistics(), fit, len(ape.error)


CASES = [(TUM_EST[0], TUM_REF), (TUM_EST[1], TUM_REF), ("KITTI_00_ORB.txt", "KITTI_00_gt.txt")]


@pytest.mark.real
@pytest.mark.parametrize("align", ["sim3", "se3", "none"])
@pytest.mark.parametrize(("est_name", "ref_name"), CASES)
def test_ate_equals_evo(est_name, ref_name, align):
    est, ref = _load_evo(est_name), _load_evo(ref_name)
    st_evo, (R_e, t_e, s_e), n_evo = _evo_ape(ref, est, align)
    max_dt = None if est_name.startswith("KITTI") else 0.01
    res = ate(_ours(est), _ours(ref), align=align, max_dt_s=max_dt)
    assert res["n_matched"] == n_evo
    for ours, theirs in [("rmse_m", "rmse"), ("mean_m", "mean"), ("median_m", "median"), ("std_m", "std"),
                         ("min_m", "min"), ("max_m", "max")]:
        assert abs(res[ours] - st_evo[theirs]) < 1e-6, (ours, res[ours], st_evo[theirs])
    np.testing.assert_allclose(res["R"], R_e, atol=1e-6)
    np.testing.assert_allclose(res["t"], t_e, atol=1e-6)
    assert abs(res["s"] - s_e) < 1e-6


@pytest.mark.real
@pytest.mark.parametrize(("est_name", "ref_name", "fmt"), [
    (TUM_EST[0], TUM_REF, "tum"), (TUM_EST[1], TUM_REF, "tum"), ("KITTI_00_ORB.txt", "KITTI_00_gt.txt", "kitti")])
def test_ate_through_the_io_readers_equals_evo(est_name, ref_name, fmt):
    """End to end with the project's own readers (skipped until ``sapling_jax.io.read_trajectory`` exists)."""
    io = pytest.importorskip("sapling_jax.io")
    if not hasattr(io, "read_trajectory"):
        pytest.skip("sapling_jax.io.read_trajectory not available yet")
    d = real_path("evo_testdata")
    est = io.read_trajectory(d / est_name, fmt=fmt)
    ref = io.read_trajectory(d / ref_name, fmt=fmt)
    st_evo, _, n_evo = _evo_ape(_load_evo(ref_name), _load_evo(est_name), "sim3")
    res = ate(est, ref, align="sim3", max_dt_s=None if fmt == "kitti" else 0.01)
    assert res["n_matched"] == n_evo
    assert abs(res["rmse_m"] - st_evo["rmse"]) < 1e-6


@pytest.mark.real
@pytest.mark.parametrize("est_name", TUM_EST)
@pytest.mark.parametrize(("delta", "unit"), [(1, "frames"), (10, "frames"), (0.1, "m")])
def test_rpe_equals_evo(est_name, delta, unit):
    est, ref = _load_evo(est_name), _load_evo(TUM_REF)
    ref_s, est_s = evo_sync.associate_trajectories(ref, est, max_diff=0.01)
    evo_unit = metrics.Unit.frames if unit == "frames" else metrics.Unit.meters
    res = rpe(_ours(est), _ours(ref), delta=delta, unit=unit)
    for relation, key in [(metrics.PoseRelation.translation_part, "m"),
                          (metrics.PoseRelation.rotation_angle_deg, "deg")]:
        m = metrics.RPE(relation, delta=delta, delta_unit=evo_unit, all_pairs=False)
        m.process_data((ref_s, est_s))
        stats = m.get_all_statistics()
        assert res["n_pairs"] == len(m.error)
        for stat in ["rmse", "mean", "median", "max"]:
            assert abs(res[f"{stat}_{key}"] - stats[stat]) < 1e-6, (stat, key)


@settings(max_examples=60, deadline=None)
@given(
    a=st.lists(st.integers(0, 10_000), min_size=1, max_size=40),
    b=st.lists(st.integers(0, 10_000), min_size=1, max_size=40, unique=True),
    max_dt=st.integers(0, 300),
)
def test_associate_stamps_matches_evo_matching_time_indices(a, b, max_dt):
    t_b = np.sort(np.asarray(b, dtype=np.int64))
    t_a = np.asarray(a, dtype=np.int64)
    ia, ib = associate_stamps(t_a, t_b, max_dt)
    ea, eb = evo_sync.matching_time_indices(t_a.astype(float), t_b.astype(float), max_diff=float(max_dt))
    np.testing.assert_array_equal(ia, ea)
    np.testing.assert_array_equal(ib, eb)


def test_associate_stamps_unsorted_and_ns_exact():
    t0 = 1_700_000_000_000_000_000
    t_b = t0 + np.array([30, 10, 20])
    ia, ib = associate_stamps(t0 + np.array([11, 26, 100]), t_b, 5)
    np.testing.assert_array_equal(ia, [0, 1])
    np.testing.assert_array_equal(ib, [1, 0])  # indices into the unsorted t_b
    # 1 ns over the limit is rejected even at epoch scale (float seconds could not tell)
    assert len(associate_stamps([t0 + 10_000_001], [t0], 10_000_000)[0]) == 0


def _synthetic(n=60, seed=0):
    rng = np.random.default_rng(seed)
    t = 1_600_000_000_000_000_000 + np.arange(n) * 100_000_000
    R = Rotation.from_rotvec(np.cumsum(rng.normal(scale=0.1, size=(n, 3)), 0)).as_matrix()
    p = np.cumsum(rng.normal(size=(n, 3)), 0)
    return Trajectory(t, make_T(R, p))


def test_ate_analytic_cases():
    ref = _synthetic()
    # est = S⁻¹ ref: a pure similarity, Sim(3) alignment recovers S and the error vanishes
    S = sim3_matrix(2.5, Rotation.from_rotvec([0.3, -1.0, 2.0]).as_matrix(), [5.0, -3.0, 1.0])
    est_T = ref.T.copy()
    est_T[:, :3, 3] = (ref.positions - S[:3, 3]) @ (S[:3, :3] / 2.5**2)  # (sR)⁻¹ (p − t)
    est_T[:, :3, :3] = S[:3, :3].T / 2.5 @ ref.T[:, :3, :3]
    res = ate(Trajectory(ref.t_ns, est_T), ref, align="sim3")
    assert res["rmse_m"] < 1e-9 and res["n_matched"] == len(ref)
    np.testing.assert_allclose(res["R"], S[:3, :3] / 2.5, atol=1e-10)
    assert res["s"] == pytest.approx(2.5, rel=1e-10)
    # a constant offset d without alignment: every error is |d|
    d = np.array([0.3, 0.4, 0.0])
    shifted = Trajectory(ref.t_ns, ref.T.copy())
    shifted.T[:, :3, 3] += d
    res = ate(shifted, ref, align="none")
    for k in ["rmse_m", "mean_m", "median_m", "max_m"]:
        assert res[k] == pytest.approx(0.5, abs=1e-12)
    assert ate(shifted, ref, align="se3")["rmse_m"] < 1e-9
    # RPE is blind to the offset and the rigid motion, Sim(3)-RPE also to the scale
    assert rpe(shifted, ref)["rmse_m"] < 1e-12
    assert rpe(Trajectory(ref.t_ns, est_T), ref, align="sim3")["rmse_m"] < 1e-9
    assert rpe(Trajectory(ref.t_ns, est_T), ref)["rmse_m"] > 0.1


def test_association_subset_and_errors():
    ref = _synthetic()
    est = ref.subset(np.arange(0, len(ref), 3))
    est.t_ns = est.t_ns + 4_000_000  # 4 ms late: still matched within 10 ms
    i_est, i_ref, *_ = align_trajectory(est, ref, "none")
    np.testing.assert_array_equal(i_ref, np.arange(0, len(ref), 3))
    np.testing.assert_array_equal(i_est, np.arange(len(est)))
    late = Trajectory(ref.t_ns + 50_000_000, ref.T)
    with pytest.raises(ValueError, match="no stamps"):
        ate(late, ref, max_dt_s=0.01)
    with pytest.raises(ValueError, match="align"):
        ate(ref, ref, align="sim2")
    with pytest.raises(ValueError, match="equal lengths"):
        ate(est, ref, max_dt_s=None)
    with pytest.raises(ValueError, match="no pose pair"):
        rpe(ref, ref, delta=1000)
    with pytest.raises(ValueError, match="unit"):
        rpe(ref, ref, unit="s")
