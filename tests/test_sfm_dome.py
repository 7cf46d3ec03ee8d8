"""``run_dome`` end to end on a semi-synthetic dome: real images (fruit_nerf), a simulated SLAM rig.

The capture's own poses, scaled to metres and moved far from the origin, are the truth ``T_M_cam``;
the SLAM trajectory is ``T_M_cam · T_base_cam⁻¹`` with noise, drift and a gap. The aligned SfM poses
must land on the truth (up to the ~2 % by which our COLMAP run and the capture's disagree, see
test_sfm_colmap.py), with the gap images still reconstructed but not used for the fit.
"""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.geometry import make_T, so3_exp
from sapling_jax.io import (
    CameraModel,
    InputError,
    RigCalibration,
    Trajectory,
    image_name_to_ns,
    ns_to_image_name,
    read_transforms_json,
)
from sapling_jax.io.cloud import Cloud
from sapling_jax.sfm import SfmConfig, rotation_errors_deg, run_dome
from sapling_jax.sfm.colmap import SfmModel
from sapling_jax.sfm.pipeline import _aligned_result

try:
    from tests.conftest import real_path
except ImportError:  # pytest run with tests/ on sys.path
    from conftest import real_path

T0_NS = 1_700_000_000_000_000_000
DT_NS = 500_000_000
GAP = [7, 8]  # images whose SLAM poses are missing (a 1.5 s hole > max_gap_s)


@pytest.mark.real
def test_dome_lands_on_the_metric_truth(tmp_path):
    root = real_path("fruit_nerf")
    ref = read_transforms_json(root / "transforms.json")
    by_name = {p.name: i for i, p in enumerate(ref.image_paths)}
    src = sorted((root / "newfruit_small").glob("*.jpg"))[:16]
    T_ref = ref.T_frame_cam[[by_name[p.name] for p in src]].copy()
    # truth in a UTM-sized map frame: the capture at 0.5 m per unit, rotated and shifted
    T_M_F = make_T(so3_exp(np.array([0.1, -0.2, 0.8])), np.array([614_000.0, 5_737_000.0, 120.0]))
    T_true = T_ref.copy()
    T_true[:, :3, 3] *= 0.5
    T_true = T_M_F @ T_true
    T_base_cam = make_T(so3_exp(np.array([-1.2, 0.3, -1.0])), np.array([0.12, 0.0, 0.06]))
    t_ns = T0_NS + DT_NS * np.arange(len(src), dtype=np.int64)
    cam_dir = tmp_path / "images" / "cam0"
    cam_dir.mkdir(parents=True)
    for p, t in zip(src, t_ns):
        (cam_dir / ns_to_image_name(int(t))).symlink_to(p)
    rng = np.random.default_rng(0)
    T_M_base = T_true @ np.linalg.inv(T_base_cam)
    T_M_base[:, :3, 3] += rng.normal(0, 0.003, (len(src), 3)) + np.linspace(0, 0.01, len(src))[:, None]
    keep = np.setdiff1d(np.arange(len(src)), GAP)
    traj = Trajectory(t_ns[keep], T_M_base[keep], frame="M1")
    rig = RigCalibration({"cam0": ref.cameras[0]}, {"cam0": T_base_cam})
    cfg = SfmConfig.from_dict({"colmap": {"max_image_size": 400, "max_num_features": 1024}})

    res = run_dome({"cam0": sorted(cam_dir.iterdir())}, rig, traj, cfg, tmp_path / "work", meta={"sapling_id": "f"})
    assert res.stats["n_no_slam_pose"] == 2 and res.stats["n_aligned_pairs"] <= 14
    assert res.stats["n_registered"] >= 15 and res.frames.frame == "M1"
    assert any("2/16 images have no SLAM pose" in w for w in res.stats["warnings"])
    ours = res.frames.T_frame_cam.copy()
    ours[:, :3, 3] += res.frames.offset
    idx = [(image_name_to_ns(p) - T0_NS) // DT_NS for p in res.frames.image_paths]
    np.testing.assert_array_equal(res.frames.t_ns, t_ns[idx])
    err = np.linalg.norm(ours[:, :3, 3] - T_true[idx, :3, 3], axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.03, err  # 2 % of a ~0.8 m dome, plus SLAM noise and drift
    assert np.median(rotation_errors_deg(ours, T_true[idx])) < 3.0
    gap_rows = [k for k, i in enumerate(idx) if i in GAP]
    assert len(gap_rows) >= 1 and err[gap_rows].max() < 0.05  # reconstructed, placed through the Sim(3)
    assert np.all(np.abs(res.frames.T_frame_cam[:, :3, 3]) < 5.0)  # re-centred: small local coordinates
    assert res.frames.meta["sapling_id"] == "f" and res.stats["mode"] == "dome"


def test_collinear_dome_is_an_input_error():
    """Cameras on a line (walking straight past): the rotation about the line is unobservable."""
    n = 10
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.linspace(0, 3, n)[:, None] * np.array([1.0, 0.5, 0.0])
    model = SfmModel([f"{k}.jpg" for k in range(n)], np.ones(n, bool), T, Cloud(np.zeros((0, 3))), [n])
    with pytest.raises(InputError, match="cannot align SfM to the reference poses: camera centres are"
                                         r" \(nearly\) collinear"):
        _aligned_result(model, T.copy(), [None] * n, np.zeros(n, np.int64), SfmConfig(), "dome", "M1")


def test_images_outside_the_trajectory_are_an_input_error(tmp_path):
    """SLAM poses from another time (wrong session, clock offset): no image can be associated."""
    cam = tmp_path / "cam0"
    cam.mkdir()
    paths = [cam / ns_to_image_name(T0_NS + DT_NS * k) for k in range(8)]
    for p in paths:
        p.write_bytes(b"")
    traj = Trajectory(T0_NS + 3_600 * 10**9 + DT_NS * np.arange(20), np.tile(np.eye(4), (20, 1, 1)), frame="M1")
    cal = RigCalibration({"cam0": CameraModel(64, 48, 32.0, 32.0, 32.0, 24.0)}, {"cam0": np.eye(4)})
    with pytest.raises(InputError, match=r"only 0/8 images have a SLAM pose within 1.0 s of the trajectory"):
        run_dome({"cam0": paths}, cal, traj, SfmConfig(), tmp_path / "work")
