"""``sapling-jax sfm`` end to end: outputs on real images, the SLAM-only mode against synthetic truth,
and the exit code / one-line error of a dome COLMAP cannot register."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from sapling_jax.io import read_colmap_model, read_transforms_json
from sapling_jax.sfm import rotation_errors_deg

try:
    from tests.conftest import REPO, real_path
except ImportError:  # pytest run with tests/ on sys.path
    from conftest import REPO, real_path

SFM_KEYS = {"n_images", "n_registered", "scale", "sim3", "align_rmse_m", "align_median_m", "n_inliers"}


def sfm_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sapling_jax.cli", "sfm", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.real
def test_reference_mode_writes_a_consistent_model(tmp_path):
    root = real_path("fruit_nerf")
    images = tmp_path / "images"
    images.mkdir()
    for p in sorted((root / "newfruit_small").glob("*.jpg"))[:10]:
        (images / p.name).symlink_to(p)
    out = tmp_path / "out"
    r = sfm_cli(f"images={images}", f"reference={root / 'transforms.json'}", f"out={out}",
                "sfm.colmap.max_image_size=400", "sfm.colmap.max_num_features=1024", "sfm.inlier_threshold_m=null")
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((out / "sfm.json").read_text())
    assert SFM_KEYS <= set(summary) and summary["n_images"] == 10 and summary["n_registered"] >= 9
    assert (out / "sfm_dome.png").stat().st_size > 10_000 and (out / "sparse.ply").is_file()
    frames = read_transforms_json(out / "transforms.json")
    assert len(frames) == summary["n_registered"]
    # the aligned COLMAP model, read back by the io reader, holds the same poses as transforms.json
    model, points = read_colmap_model(out / "colmap", images_dir=images)
    assert len(points) == summary["n_points"]
    by_name = {p.name: i for i, p in enumerate(model.image_paths)}
    T_model = model.T_frame_cam[[by_name[p.name] for p in frames.image_paths]]
    T_model[:, :3, 3] += model.offset
    T_ours = frames.T_frame_cam.copy()
    T_ours[:, :3, 3] += frames.offset
    np.testing.assert_allclose(T_model, T_ours, atol=1e-6)


def test_slam_mode_poses_match_the_synthetic_truth(tiny_world, tmp_path):
    dome = json.loads((tiny_world / "ground_truth" / "domes.json").read_text())[0]
    world = json.loads((tiny_world / "ground_truth" / "world.json").read_text())
    r = sfm_cli(f"domes={tiny_world / 'ground_truth' / 'domes.json'}", f"dome={dome['sapling_id']}",
                f"session={dome['session']}", "mode=slam", f"out={tmp_path}")
    assert r.returncode == 0, r.stderr[-2000:]
    frames = read_transforms_json(tmp_path / "transforms.json")
    truth = read_transforms_json(tiny_world / "ground_truth" / "saplings" / dome["sapling_id"] / dome["session"]
                                 / "transforms.json")
    assert len(frames) == len(truth) == json.loads((tmp_path / "sfm.json").read_text())["n_registered"]
    key = {(p.parent.name, p.name): i for i, p in enumerate(truth.image_paths)}
    idx = [key[(p.parent.name, p.name)] for p in frames.image_paths]
    T_W_cam = truth.T_frame_cam[idx].copy()
    T_W_cam[:, :3, 3] += truth.offset
    T_M_cam = np.asarray(world["sessions"][dome["session"]]["T_M_W"]) @ T_W_cam
    ours = frames.T_frame_cam.copy()
    ours[:, :3, 3] += frames.offset
    err = np.linalg.norm(ours[:, :3, 3] - T_M_cam[:, :3, 3], axis=1)
    drift = world["sessions"][dome["session"]]["drift"]["max_error_m"]
    # SLAM noise (4 mm) + drift, no more: the rig extrinsics and the interpolation are right
    assert err.max() < drift + 0.02, (err.max(), drift)
    assert np.median(rotation_errors_deg(ours, T_M_cam)) < 1.0
    assert frames.frame.startswith("M") and np.allclose(frames.offset, T_M_cam[:, :3, 3].mean(0), atol=drift + 0.02)
    # the box stands on the ground (from the LiDAR scans of the dome), holds the whole sapling and no more
    sap = next(s for s in world["saplings"] if s["id"] == dome["sapling_id"])
    base_M = (np.asarray(world["sessions"][dome["session"]]["T_M_W"]) @ np.r_[sap["position_W"], 1.0])[:3]
    lo, hi = frames.aabb + frames.offset
    assert base_M[2] - 0.3 - drift < lo[2] < base_M[2] + drift, (lo[2], base_M[2])
    assert hi[2] > base_M[2] + sap["height_m"] - drift
    assert np.all(lo[:2] < base_M[:2]) and np.all(hi[:2] > base_M[:2])


def test_unregistrable_dome_exits_2_with_one_line(tiny_world, tmp_path):
    """64×48 px images give SIFT nothing to match: the stage must say so with numbers, not crash."""
    dome = json.loads((tiny_world / "ground_truth" / "domes.json").read_text())[0]
    r = sfm_cli(f"domes={tiny_world / 'ground_truth' / 'domes.json'}", f"dome={dome['sapling_id']}",
                f"session={dome['session']}", "centre=null", "sfm.colmap.max_num_features=256", f"out={tmp_path}")
    assert r.returncode == 2
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("sapling-jax sfm: error:")]
    assert len(err) == 1 and "allow_partial" in err[0], r.stderr[-1000:]
    m = re.search(r"COLMAP registered (\d+)/96 images \((\d+\.\d) % < 50 %", err[0])
    assert m and int(m.group(1)) < 48 and float(m.group(2)) == round(100 * int(m.group(1)) / 96, 1)
    assert not (tmp_path / "transforms.json").exists()


@pytest.mark.parametrize("setting", ["sfm.interpolation=spline", "sfm.mad_k=0"])
def test_bad_alignment_setting_exits_2_before_any_work(tiny_world, tmp_path, setting):
    dome = json.loads((tiny_world / "ground_truth" / "domes.json").read_text())[0]
    r = sfm_cli(f"domes={tiny_world / 'ground_truth' / 'domes.json'}", f"dome={dome['sapling_id']}",
                f"session={dome['session']}", setting, f"out={tmp_path}")
    assert r.returncode == 2
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("sapling-jax sfm: error:")]
    assert len(err) == 1 and setting.split("=")[0].split(".")[1] in err[0], r.stderr[-1000:]
    assert not (tmp_path / "transforms.json").exists() and not (tmp_path / "colmap_work").exists()
