"""COLMAP run by our code on real images (fruit_nerf), aligned to the capture's own transforms.json.

The reference poses come from an independent COLMAP run (nerfstudio's colmap2nerf), read by
``sapling_jax.io``; the aligned model written through pycolmap's own Sim(3) transform is a second,
independent check of how we move cameras.
"""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from sapling_jax.io import InputError, read_transforms_json
from sapling_jax.sfm import SfmConfig, aligned_reconstruction, rotation_errors_deg, run_reference, scene_extent

try:
    from tests.conftest import real_path
except ImportError:  # pytest run with tests/ on sys.path
    from conftest import real_path

pytestmark = pytest.mark.real

FAST = {"colmap": {"max_image_size": 400, "max_num_features": 1024, "matchers": ["sequential", "exhaustive"]},
        "inlier_threshold_m": None, "inlier_threshold_rel": 0.05}


@pytest.fixture(scope="module")
def fruit():
    root = real_path("fruit_nerf")
    reference = read_transforms_json(root / "transforms.json")
    images = sorted((root / "newfruit_small").glob("*.jpg"))
    return reference, images


@pytest.fixture(scope="module")
def aligned(fruit, tmp_path_factory):
    reference, images = fruit
    return run_reference(images[:16], reference, SfmConfig.from_dict(FAST), tmp_path_factory.mktemp("colmap"))


def test_registers_and_aligns_to_the_reference(fruit, aligned):
    reference, images = fruit
    res = aligned
    assert res.stats["n_images"] == 16 and res.stats["n_registered"] >= 15
    by_name = {p.name: i for i, p in enumerate(reference.image_paths)}
    idx = [by_name[p.name] for p in res.frames.image_paths]
    ref_T = reference.T_frame_cam[idx].copy()
    ref_T[:, :3, 3] += reference.offset
    ours = res.frames.T_frame_cam.copy()
    ours[:, :3, 3] += res.frames.offset
    err = np.linalg.norm(ours[:, :3, 3] - ref_T[:, :3, 3], axis=1)
    extent = scene_extent(ref_T[:, :3, 3])
    rmse_rel = np.sqrt(np.mean(err**2)) / extent
    # the reference is another COLMAP run (other settings, refined intrinsics): they agree to ~2 %, ~1.5°
    assert rmse_rel < 0.04, f"aligned camera-centre RMSE {100 * rmse_rel:.2f} % of the scene size"
    assert res.stats["align_rmse_rel"] <= rmse_rel + 1e-12  # the summary's RMSE is over the inliers
    assert np.median(rotation_errors_deg(ours, ref_T)) < 3.0
    assert res.stats["n_points"] > 100 and res.frames.frame == (reference.frame or "reference")


def test_aligned_model_agrees_with_pycolmap_transform(aligned):
    """Our Sim(3) on camera poses == pycolmap's ``Reconstruction.transform`` on the same model."""
    res = aligned
    rec = aligned_reconstruction(res.model.reconstruction, res.S_M_F)
    by_name = {im.name.split("/")[-1]: im for im in rec.images.values() if im.has_pose}
    ours = res.frames.T_frame_cam.copy()
    ours[:, :3, 3] += res.frames.offset
    for T, p in zip(ours, res.frames.image_paths):
        T_cam_M = np.eye(4)
        T_cam_M[:3] = by_name[p.name].cam_from_world().matrix()
        np.testing.assert_allclose(np.linalg.inv(T_cam_M), T, atol=1e-9)
    xyz = np.array([q.xyz for q in rec.points3D.values()])
    np.testing.assert_allclose(np.sort(xyz, axis=0), np.sort(res.points.xyz, axis=0), atol=1e-9)


def test_partial_registration_fails_unless_allowed(fruit, tmp_path):
    reference, images = fruit
    rng = np.random.default_rng(0)
    noise = []
    for k in range(7):  # same size as the real images, no matchable structure
        p = tmp_path / "noise" / f"noise_{k}.jpg"
        p.parent.mkdir(exist_ok=True)
        iio.imwrite(p, rng.integers(0, 255, (806, 605, 3), dtype=np.uint8))
        noise.append(p)
    ref = reference.subset(np.arange(len(reference)))
    ref.image_paths += noise  # the noise images "have" reference poses, so only registration fails
    ref.cameras += [ref.cameras[0]] * len(noise)
    ref.T_frame_cam = np.concatenate([ref.T_frame_cam, ref.T_frame_cam[:len(noise)]])
    inputs = images[:5] + noise
    with pytest.raises(InputError, match=r"registered 5/12 images \(41.7 % < 50 %.*allow_partial"):
        run_reference(inputs, ref, SfmConfig.from_dict(FAST), tmp_path / "w1")
    res = run_reference(inputs, ref, SfmConfig.from_dict({**FAST, "allow_partial": True}), tmp_path / "w2")
    assert res.stats["n_registered"] == 5 and any("5/12" in w for w in res.stats["warnings"])


def test_bad_inputs_name_the_problem(fruit, tmp_path):
    reference, images = fruit
    with pytest.raises(InputError, match="too few images for SfM: 3 < min_images=5"):
        run_reference(images[:3], reference, SfmConfig.from_dict(FAST), tmp_path)
    strangers = [Path(tmp_path) / f"other_{k}.jpg" for k in range(6)]
    with pytest.raises(InputError, match="none of the 6 images is in the reference"):
        run_reference(strangers, reference, SfmConfig.from_dict(FAST), tmp_path)
