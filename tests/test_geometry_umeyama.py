"""Umeyama vs evo on real trajectories, exact recovery of random Sim(3)s, RANSAC with outliers, degeneracy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from sapling_jax.geometry import DegenerateError, robust_umeyama, umeyama

try:
    from tests.conftest import real_path
except ImportError:  # pytest run with tests/ as rootdir-relative path
    from conftest import real_path

evo_geometry = pytest.importorskip("evo.core.geometry", reason="evo is the test oracle (dev extra)")


def _evo_pairs(est_name: str, ref_name: str):
    """Matched (est, ref) positions exactly as evo associates them."""
    from evo.core import sync
    from evo.tools import file_interface

    d = real_path("evo_testdata")
    if est_name.startswith("KITTI"):
        est = file_interface.read_kitti_poses_file(d / est_name)
        ref = file_interface.read_kitti_poses_file(d / ref_name)
    else:
        est = file_interface.read_tum_trajectory_file(d / est_name)
        ref = file_interface.read_tum_trajectory_file(d / ref_name)
        ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
    return est.positions_xyz, ref.positions_xyz


CASES = [
    ("freiburg1_xyz-rgbdslam.txt", "freiburg1_xyz-groundtruth.txt"),
    ("freiburg1_xyz-ORB_kf_mono.txt", "freiburg1_xyz-groundtruth.txt"),
    ("KITTI_00_ORB.txt", "KITTI_00_gt.txt"),
]


@pytest.mark.real
@pytest.mark.parametrize("with_scale", [True, False])
@pytest.mark.parametrize(("est_name", "ref_name"), CASES)
def test_umeyama_equals_evo_on_real_trajectories(est_name, ref_name, with_scale):
    src, dst = _evo_pairs(est_name, ref_name)
    R_e, t_e, s_e = evo_geometry.umeyama_alignment(src.T, dst.T, with_scale)
    R, t, s = umeyama(src, dst, with_scale=with_scale)
    np.testing.assert_allclose(R, R_e, atol=1e-6)
    np.testing.assert_allclose(t, t_e, atol=1e-6)
    assert abs(s - s_e) < 1e-6
    # and the fit is a proper rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), log_s=st.floats(-4, 4), n=st.integers(3, 40))
def test_umeyama_recovers_random_sim3_exactly(seed, log_s, n):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(n, 3)) * rng.uniform(0.1, 10)
    R_true = Rotation.random(random_state=seed).as_matrix()
    t_true = rng.normal(size=3) * 100
    s_true = float(np.exp(log_s))
    dst = s_true * src @ R_true.T + t_true
    R, t, s = umeyama(src, dst, with_scale=True)
    np.testing.assert_allclose(R, R_true, atol=1e-8)
    assert s == pytest.approx(s_true, rel=1e-9)
    np.testing.assert_allclose(t, t_true, atol=1e-7 * max(1.0, s_true * np.abs(src).max()))


def test_umeyama_without_scale_recovers_rigid_motion_and_ignores_scale():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(50, 3))
    R_true = Rotation.random(random_state=1).as_matrix()
    dst = src @ R_true.T + [1.0, 2.0, 3.0]
    R, t, s = umeyama(src, dst, with_scale=False)
    assert s == 1.0
    np.testing.assert_allclose(R, R_true, atol=1e-12)
    np.testing.assert_allclose(t, [1, 2, 3], atol=1e-12)
    # with a true scale of 2, the rigid fit keeps s = 1 and still finds R (rotation is scale-independent)
    R2, _, s2 = umeyama(src, 2 * dst, with_scale=False)
    assert s2 == 1.0
    np.testing.assert_allclose(R2, R_true, atol=1e-12)


def test_umeyama_handles_reflection_case_as_proper_rotation():
    # a mirrored cloud: the best *rotation* still has det +1 (Kabsch sign fix)
    rng = np.random.default_rng(2)
    src = rng.normal(size=(30, 3))
    dst = src * [1, 1, -1]
    R, _, _ = umeyama(src, dst)
    assert np.linalg.det(R) == pytest.approx(1.0)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), with_scale=st.booleans())
def test_robust_umeyama_with_30_percent_outliers(seed, with_scale):
    rng = np.random.default_rng(seed)
    n = 200
    src = rng.uniform(-5, 5, size=(n, 3))
    R_true = Rotation.random(random_state=seed).as_matrix()
    t_true = rng.normal(size=3) * 10
    s_true = float(rng.uniform(0.5, 2.0)) if with_scale else 1.0
    dst = s_true * src @ R_true.T + t_true + rng.normal(scale=0.005, size=(n, 3))
    bad = rng.permutation(n)[: int(0.3 * n)]
    # each outlier is moved by 2–20 m along every axis: far outside the 5 cm threshold
    dst[bad] += rng.uniform(2, 20, size=(len(bad), 3)) * rng.choice([-1, 1], size=(len(bad), 3))
    R, t, s, inliers = robust_umeyama(src, dst, with_scale=with_scale, threshold=0.05, seed=0)
    truth = np.ones(n, bool)
    truth[bad] = False
    np.testing.assert_array_equal(inliers, truth)
    np.testing.assert_allclose(R, R_true, atol=2e-3)
    assert s == pytest.approx(s_true, rel=1e-3)
    np.testing.assert_allclose(t, t_true, atol=0.02)
    # the plain fit is visibly wrong on the same data, so the test can tell the two apart
    R_plain, t_plain, _ = umeyama(src, dst, with_scale=with_scale)
    assert np.abs(t_plain - t_true).max() > 0.05 or np.abs(R_plain - R_true).max() > 0.01
    # deterministic for a seed
    np.testing.assert_array_equal(robust_umeyama(src, dst, with_scale, threshold=0.05, seed=0)[3], inliers)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), kind=st.sampled_from(["few", "collinear", "static"]),
       n=st.integers(3, 30), scale=st.floats(1e-3, 1e5))
def test_degenerate_inputs_raise_property(seed, kind, n, scale):
    rng = np.random.default_rng(seed)
    other = rng.normal(size=(n, 3)) * scale
    if kind == "few":
        bad, other, match = other[: n % 3], other[: n % 3], "at least 3"
    elif kind == "collinear":
        bad = rng.normal(size=3) * scale + np.outer(rng.normal(size=n), rng.normal(size=3)) * scale
        match = "collinear"
    else:
        bad = np.tile(rng.normal(size=3) * scale, (n, 1))
        match = "static"
    for a, b in [(bad, other), (other, bad)]:
        with pytest.raises(DegenerateError, match=match):
            umeyama(a, b)
        with pytest.raises(DegenerateError, match=match):
            robust_umeyama(a, b)


def test_degenerate_inputs_raise_clear_errors():
    rng = np.random.default_rng(4)
    with pytest.raises(DegenerateError, match="at least 3"):
        umeyama(rng.normal(size=(2, 3)), rng.normal(size=(2, 3)))
    line = np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 3.0]) + [5, 5, 5]
    with pytest.raises(DegenerateError, match="collinear"):
        umeyama(line, line + 1.0)
    static = np.tile([[1.0, 2.0, 3.0]], (10, 1))
    with pytest.raises(DegenerateError, match="static"):
        umeyama(static, rng.normal(size=(10, 3)))
    with pytest.raises(DegenerateError, match="dst points are static"):
        umeyama(rng.normal(size=(10, 3)), static)
    with pytest.raises(DegenerateError, match="collinear"):
        robust_umeyama(line, line)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        umeyama(rng.normal(size=(10, 2)), rng.normal(size=(10, 2)))
    with pytest.raises(ValueError, match="NaN"):
        umeyama(np.full((5, 3), np.nan), rng.normal(size=(5, 3)))
    assert issubclass(DegenerateError, ValueError)
    # planar (rank 2) point sets are fine: the rotation is still determined
    plane = np.c_[rng.normal(size=(20, 2)), np.zeros(20)]
    R_true = Rotation.random(random_state=4).as_matrix()
    R, _, _ = umeyama(plane, plane @ R_true.T)
    np.testing.assert_allclose(R, R_true, atol=1e-10)
