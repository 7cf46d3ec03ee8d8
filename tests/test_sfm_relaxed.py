"""The relaxed COLMAP pass (ratio test 0.9 when the strict pass registers < ``relax_below_frac``; off by
default), on real images (fruit_nerf) starved of features, aligned to the capture's own poses (an
independent COLMAP run)."""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.io import read_transforms_json
from sapling_jax.sfm import align_to_slam, scene_extent
from sapling_jax.sfm.colmap import ColmapOptions, run_colmap

try:
    from tests.conftest import real_path
except ImportError:  # pytest run with tests/ on sys.path
    from conftest import real_path

pytestmark = pytest.mark.real

# 160 px, 200 features: the strict pass keeps about half of 16 images
STARVED = dict(max_image_size=160, max_num_features=200, matchers=("sequential",))


def test_relaxed_pass_runs_below_the_fraction_and_keeps_a_model_that_fits_the_reference(tmp_path):
    root = real_path("fruit_nerf")
    ref = read_transforms_json(root / "transforms.json")
    images = sorted((root / "newfruit_small").glob("*.jpg"))[:16]
    cams = [ref.cameras[0]] * len(images)
    strict = run_colmap(images, tmp_path / "strict", cams, opts=ColmapOptions(**STARVED, relax_below_frac=0.0))
    assert "relaxed_pass" not in strict.runtime_s and not strict.relaxed
    assert strict.n_registered < 0.9 * len(images)  # the case the relaxed pass is for
    both = run_colmap(images, tmp_path / "both", cams, opts=ColmapOptions(**STARVED, relax_below_frac=0.9))
    assert "relaxed_pass" in both.runtime_s and (tmp_path / "both" / "relaxed" / "database.db").is_file()
    assert both.n_registered >= strict.n_registered and both.relaxed == (both.n_registered > strict.n_registered)
    # the kept model, robustly aligned to the capture's poses, has at least as many cameras consistent with them
    # (RMSE < 4 % of the scene) as the strict one: a looser match may add a wrong image, never lose good ones
    by_name = {p.name: i for i, p in enumerate(ref.image_paths)}
    consistent = {}
    for name, model in (("strict", strict), ("both", both)):
        reg = np.flatnonzero(model.registered)
        T_ref = ref.T_frame_cam[[by_name[images[i].name] for i in reg]]
        al = align_to_slam(model.T_F_cam[reg], T_ref, threshold_m=None, threshold_rel=0.05)
        assert al.rmse_m / scene_extent(T_ref[:, :3, 3]) < 0.04
        consistent[name] = al.n_inliers
    assert consistent["both"] >= consistent["strict"] >= 0.4 * len(images)


def test_no_relaxed_pass_when_the_ratio_is_already_loose(tmp_path):
    root = real_path("fruit_nerf")
    ref = read_transforms_json(root / "transforms.json")
    images = sorted((root / "newfruit_small").glob("*.jpg"))[:6]
    opts = ColmapOptions(**{**STARVED, "max_image_size": 120}, max_ratio=0.9)
    model = run_colmap(images, tmp_path, [ref.cameras[0]] * len(images), opts=opts)
    assert "relaxed_pass" not in model.runtime_s and not (tmp_path / "relaxed").exists()
