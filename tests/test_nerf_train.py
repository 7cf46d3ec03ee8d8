"""Training, rendering, export and the train CLI on an analytic scene: a sphere of radius 0.3 whose
colour is ``½ + ½ p/r`` at surface point ``p``, in front of a white background, rendered exactly by
ray–sphere intersection. Held-out views and back-projected depths are checked against that truth."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from hydra import compose, initialize_config_dir

from sapling_jax.io import CameraModel, Frames, InputError, write_image, write_transforms_json
from sapling_jax.nerf.data import holdout_split
from sapling_jax.nerf.export import density_cloud, depth_cloud, to_frame
from sapling_jax.nerf.rays import pixel_directions
from sapling_jax.nerf.renderer import render_camera_rays
from sapling_jax.nerf.train import TrainingDiverged, train
from tests.conftest import look_at

REPO = Path(__file__).resolve().parents[1]
RADIUS = 0.3
TINY = ["nerf=cpu", "nerf.model.grid.n_levels=6", "nerf.model.grid.log2_table=12", "nerf.model.grid.finest_cell=0",
        "nerf.model.grid.max_resolution=64", "nerf.model.density_hidden=16", "nerf.model.color_hidden=16",
        "nerf.model.appearance_dim=0", "nerf.model.density_bias=-1.0", "nerf.model.background=white",
        "nerf.sampler.n_steps=64",
        "nerf.sampler.sample_budget=8192", "nerf.sampler.n_rays=1024", "nerf.sampler.min_rays=1024",
        "nerf.sampler.max_rays=2048", "nerf.sampler.eval_budget=32768", "nerf.occupancy.resolution=32",
        "nerf.occupancy.n_cells=8192", "nerf.occupancy.start_step=8", "nerf.occupancy.warmup_steps=16",
        "nerf.occupancy.update_every=8", "nerf.optim.schedule=constant", "train.tensorboard=false",
        "train.progress=false", "train.checkpoint_every=0", "data.path=unused"]


def config(out: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        return compose("train", overrides=[*TINY, f"out={out}", *overrides])


def sphere_view(cam: CameraModel, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact image and depth (inf on a miss) of the sphere seen by ``cam`` at ``T``."""
    d = pixel_directions(cam) @ T[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = T[:3, 3]
    b = d @ o
    disc = b * b - (o @ o - RADIUS**2)
    hit = disc > 0
    t = -b - np.sqrt(np.maximum(disc, 0))
    p = o + t[:, None] * d
    rgb = np.where(hit[:, None], 0.5 + 0.5 * p / RADIUS, 1.0)
    return rgb.reshape(cam.height, cam.width, 3).astype(np.float32), np.where(hit, t, np.inf)


def sphere_frames(root: Path, n: int = 18, size: int = 32) -> Frames:
    cam = CameraModel(size, size, 1.1 * size, 1.1 * size, size / 2, size / 2)
    poses, paths = [], []
    for i in range(n):
        a, el = 2 * np.pi * i / n, 0.2 + 0.5 * (i % 3) / 2
        T = look_at(1.6 * np.array([np.cos(a) * np.cos(el), np.sin(a) * np.cos(el), np.sin(el)]))
        poses.append(T)
        paths.append(root / "images" / f"{i:03d}.png")
        write_image(paths[-1], sphere_view(cam, T)[0])
    frames = Frames(paths, [cam] * n, np.stack(poses), offset=np.array([500000.0, 5700000.0, 100.0]), frame="M1",
                    aabb=np.array([[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]]))
    write_transforms_json(root / "transforms.json", frames)
    return frames


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("sphere")
    frames = sphere_frames(root)
    tr, te = holdout_split(len(frames), 6)
    res = train(frames.subset(tr), config(root / "run", "train.max_steps=150"), root / "run")
    return frames, frames.subset(te), res, root


def test_held_out_views_match_the_analytic_sphere(scene):
    _, test, res, _ = scene
    psnrs = []
    for cam, T in zip(test.cameras, test.T_frame_cam, strict=True):
        out = render_camera_rays(res.model, res.params, T[:3, :3], T[:3, 3], pixel_directions(cam), res.grid,
                                 res.scene.eval_render())
        gt = sphere_view(cam, T)[0].reshape(-1, 3)
        psnrs.append(-10 * np.log10(np.mean((np.clip(out["rgb"], 0, 1) - gt) ** 2)))
    assert np.mean(psnrs) > 20.0, psnrs  # 150 steps of a tiny model: ~22 dB
    summary = (res.run_dir / "train.json").read_text()
    assert '"samples_per_second"' in summary and (res.run_dir / "config.yaml").exists()


def test_depth_backprojection_lies_on_the_sphere_and_offset_is_added(scene):
    frames, test, res, _ = scene
    cloud = depth_cloud(res.model, res.params, res.grid, res.scene, test, acc_threshold=0.9)
    r = np.linalg.norm(cloud.xyz, axis=1)
    assert len(cloud) > 200
    assert np.median(np.abs(r - RADIUS)) < 0.05  # a pixel spans ~3.7 cm at the sphere; 150 steps
    dense = density_cloud(res.model, res.params, res.grid, res.scene, voxel=0.02, opacity_threshold=0.5)
    assert len(dense) > 100 and np.percentile(np.linalg.norm(dense.xyz, axis=1), 95) < RADIUS + 0.05
    mapped = to_frame(cloud, frames.offset)
    np.testing.assert_allclose(mapped.xyz - frames.offset, cloud.xyz, atol=1e-6)


def _sphere_surface(n: int = 20000) -> np.ndarray:
    """Fibonacci points on the true sphere (spacing ~0.4 cm)."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    a = np.pi * (1 + 5**0.5) * k
    return RADIUS * np.column_stack([np.sqrt(1 - z * z) * np.cos(a), np.sqrt(1 - z * z) * np.sin(a), z])


def test_exported_cloud_is_a_surface_not_a_fog(scene):
    """Median-depth export from the training views against the analytic surface: accuracy and F-score
    that a fog filling the sphere's neighbourhood (the box ±5 cm around it) cannot reach."""
    from sapling_jax.eval.cloud_metrics import compare_clouds

    frames, _, res, _ = scene
    train_views = frames.subset(holdout_split(len(frames), 6)[0])
    cloud = depth_cloud(res.model, res.params, res.grid, res.scene, train_views, acc_threshold=0.5, stride=2)
    truth = _sphere_surface()
    m = compare_clouds(cloud.xyz, truth, thresholds=(0.02, 0.05))
    ok = lambda m: m["accuracy_m"] < 0.06 and m["accuracy_median_m"] < 0.045 and m["fscore@0.05"] > 0.65  # noqa: E731
    assert ok(m), m  # 150 steps of a tiny model at 32 px (3.7 cm pixels): ~4.6 / 3.2 cm, F@5cm ~0.72
    rng = np.random.default_rng(0)
    fog = rng.uniform(-RADIUS - 0.05, RADIUS + 0.05, (len(cloud), 3))
    fog_m = compare_clouds(fog, truth, thresholds=(0.02, 0.05))
    assert not ok(fog_m), fog_m  # ~8.6 / 7.8 cm, F@5cm ~0.49


def test_resume_reproduces_an_uninterrupted_run(tmp_path, scene):
    frames = scene[0]
    full = train(frames, config(tmp_path / "a", "train.max_steps=12"), tmp_path / "a")
    train(frames, config(tmp_path / "b", "train.max_steps=6"), tmp_path / "b")
    resumed = train(frames, config(tmp_path / "b", "train.max_steps=12", "resume=true"), tmp_path / "b")
    assert resumed.steps == 12
    for a, b in zip(jax.tree_util.tree_leaves(full.params), jax.tree_util.tree_leaves(resumed.params), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-7)
    with pytest.raises(InputError, match="another config"):
        train(frames, config(tmp_path / "b", "train.max_steps=14", "resume=true",
                             "nerf.model.grid.log2_table=11"), tmp_path / "b")


def test_load_trained_restores_the_trained_field_and_checks_shapes(tmp_path, scene):
    """The loaded field is the trained one (parameters and grid, without building an optimiser); a checkpoint
    whose arrays do not fit the run's model is an InputError naming the array."""
    import json

    from omegaconf import OmegaConf

    from sapling_jax.nerf.checkpoint import fingerprint
    from sapling_jax.nerf.scene import shape_config
    from sapling_jax.nerf.trained import load_trained

    res, root = scene[2], scene[3]
    tf = load_trained(root / "run")
    for a, b in zip(jax.tree_util.tree_leaves(res.params), jax.tree_util.tree_leaves(tf.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(res.grid.bitfield), np.asarray(tf.grid.bitfield))
    bad = tmp_path / "run"
    shutil.copytree(root / "run", bad)
    cfg = OmegaConf.load(bad / "config.yaml")
    cfg.nerf.model.grid.log2_table = 11  # a smaller table than the saved one, under a matching fingerprint
    OmegaConf.save(cfg, bad / "config.yaml")
    info = json.loads((bad / "checkpoints" / "latest.json").read_text())
    info["fingerprint"] = fingerprint(shape_config(cfg))
    (bad / "checkpoints" / "latest.json").write_text(json.dumps(info))
    with pytest.raises(InputError, match="hash_tables.*the model needs"):
        load_trained(bad)


class ShiftPoses:
    """A test pose plug-in: learnable per-camera translations added to the true poses."""

    def init(self, frames):
        self.T = np.asarray(frames.T_frame_cam)
        return {"dt": jnp.zeros((len(frames), 3))}

    def camera_poses(self, params, cam_idx):
        T = jnp.asarray(self.T, jnp.float32)
        return T[cam_idx, :3, :3], T[cam_idx, :3, 3] + params["dt"][cam_idx]

    def loss(self, params, step):
        return 1e-3 * jnp.sum(params["dt"] ** 2)

    def optimizer(self):
        return optax.adam(1e-3)


def test_pose_plugin_gets_gradients_and_depth_loss_runs(tmp_path, scene):
    frames = scene[0].subset(np.arange(6))
    depths = []
    for cam, T in zip(frames.cameras, frames.T_frame_cam, strict=True):
        t = sphere_view(cam, T)[1]
        depths.append(np.where(np.isfinite(t), t, 0.0).reshape(cam.height, cam.width))
    res = train(frames, config(tmp_path, "train.max_steps=4", "nerf.loss.depth=0.1"), tmp_path,
                coupling=ShiftPoses(), depths=depths)
    dt = np.asarray(res.pose_params["dt"])
    assert np.abs(dt).max() > 1e-5  # Adam moved every camera that was sampled
    assert "loss_depth" in res.history[-1]


def test_max_seconds_count_from_the_end_of_the_compiling_first_step(tmp_path, scene):
    """A 1 ms budget is shorter than any step, yet training goes past the first step (which compiles): a loaded
    machine's compile time does not eat the budget. (The resume test's frames and max_steps: its compiled step.)"""
    res = train(scene[0], config(tmp_path, "train.max_steps=12", "train.max_seconds=0.001"), tmp_path)
    assert 2 <= res.steps < 12


def test_nan_in_training_stops_with_step_and_cause(tmp_path, scene):
    frames = scene[0]
    images = [np.full((32, 32, 3), np.nan, np.float32) for _ in range(len(frames))]
    with pytest.raises(TrainingDiverged, match="step 0: non-finite") as err:
        train(frames, config(tmp_path, "train.max_steps=12"), tmp_path, images=images)  # the resume test's step
    assert err.value.step == 0


def test_bad_frames_give_clear_errors(tmp_path, scene):
    frames = scene[0]
    cfg = config(tmp_path, "train.max_steps=1")
    missing = frames.subset(np.arange(4))
    missing.image_paths[2] = tmp_path / "nope.png"
    with pytest.raises(InputError, match="nope.png"):
        train(missing, cfg, tmp_path)
    nan_pose = frames.subset(np.arange(4))
    nan_pose.T_frame_cam[1, 0, 3] = np.nan
    with pytest.raises(InputError, match="frame 1 .* not finite"):
        train(nan_pose, cfg, tmp_path)
    skew = frames.subset(np.arange(4))
    skew.T_frame_cam[3, :3, :3] *= 1.1
    with pytest.raises(InputError, match="frame 3 .* not orthonormal"):
        train(skew, cfg, tmp_path)
    empty = frames.subset(np.arange(4))
    empty.aabb = np.array([[0.0, 0, 0], [0.0, 1, 1]])
    with pytest.raises(InputError, match="empty or invalid aabb"):
        train(empty, cfg, tmp_path)


def test_train_cli_data_override(tmp_path, scene):
    from experiments.train import rewrite_data_override

    root = scene[3]
    argv = rewrite_data_override([f"data={root / 'transforms.json'}", "data.downscale=2", "out=x"])
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose("train", overrides=argv)
    assert cfg.data.path == str(root / "transforms.json") and cfg.data.downscale == 2
    bad = tmp_path / "transforms.json"
    shutil.copy(root / "transforms.json", bad)
    text = bad.read_text().replace("images/003.png", "images/missing.png")
    bad.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "sapling_jax.cli", "train", f"data={bad}", f"out={tmp_path / 'o'}",
                           "data.downscale=2"], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 2
    assert "missing.png" in proc.stderr.strip().splitlines()[-1]


# --- one compiled program for every sapling of a preset ----------------------------------------------------------
SHARED = ["nerf.model.appearance_dim=4", "nerf.model.grid.finest_cell=0.02", "train.max_steps=10", "train.log_every=1"]


def _sphere_scene(n: int, box: list[list[float]], radius: float = 1.6, size: int = 32):
    """``n`` in-memory views (no files) of the sphere from distance ``radius``, with the sapling box ``box``."""
    cam = CameraModel(size, size, 1.1 * size, 1.1 * size, size / 2, size / 2)
    poses = [look_at(radius * np.array([np.cos(a) * np.cos(el), np.sin(a) * np.cos(el), np.sin(el)]))
             for a, el in ((2 * np.pi * i / n, 0.2 + 0.25 * (i % 3)) for i in range(n))]
    frames = Frames([f"view{i}.png" for i in range(n)], [cam] * n, np.stack(poses), aabb=np.array(box))
    return frames, [sphere_view(cam, T)[0] for T in poses]


@pytest.fixture(scope="module")
def two_saplings(tmp_path_factory):
    """Scenes A (15 views, unit box) and B (12 views, another box and hash N_max) trained in turn with a fresh
    persistent compilation cache, each run's compiles logged; the cache is switched off again afterwards."""
    import jax.experimental.compilation_cache.compilation_cache as cc

    from sapling_jax.nerf.compile_log import CompileLog

    root = tmp_path_factory.mktemp("buckets")
    a = _sphere_scene(15, [[-0.5] * 3, [0.5] * 3])
    b = _sphere_scene(12, [[-0.6, -0.45, -0.55], [0.55, 0.6, 0.5]], radius=1.7)
    min_s = jax.config.jax_persistent_cache_min_compile_time_secs
    cc.reset_cache()
    jax.config.update("jax_compilation_cache_dir", str(root / "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    runs = {}
    try:
        for name, (frames, images) in (("a", a), ("b", b)):
            with CompileLog() as log:
                res = train(frames, config(root / name, *SHARED), root / name, images=images)
                T = frames.T_frame_cam[0]
                view = render_camera_rays(res.model, res.params, T[:3, :3], T[:3, 3],
                                          pixel_directions(frames.cameras[0]), res.grid, res.scene.eval_render())
            runs[name] = (frames, images, res, view, log)
    finally:
        jax.config.update("jax_compilation_cache_dir", None)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", min_s)
        cc.reset_cache()
    return runs, root


def test_second_sapling_compiles_nothing_new(two_saplings):
    """B differs from A in image count, box, hash N_max and pixels, but pads to the same shapes: every program it
    needs (train step, Adam update, occupancy update, render chunk) is A's, from memory or the persistent cache."""
    runs, _ = two_saplings
    ra, rb = runs["a"][2], runs["b"][2]
    assert ra.scene.field.grid.max_resolution != rb.scene.field.grid.max_resolution  # 50 vs 58
    assert ra.scene.render.aabb != rb.scene.render.aabb and ra.scene.field.n_images != rb.scene.field.n_images
    log_a, log_b = runs["a"][4], runs["b"][4]
    for name in ("loss_fn", "apply_update", "occ_fn", "_render_chunk"):
        assert log_a.count("compile", f"jit({name})") >= 1, (name, log_a.seconds())  # A compiled it
        assert log_b.count("compile", f"jit({name})") <= 1, (name, log_b.seconds())  # B read it back (or had it)
    assert log_a.cache["hits"] < log_a.cache["requests"]  # A missed
    # every XLA compile B triggered was a persistent-cache read; the train step itself came from memory
    assert log_b.count("compile") == log_b.cache["hits"] == log_b.cache["requests"], log_b.events["compile"]
    assert log_b.count("trace", "loss_fn") == 0


def test_density_export_of_a_second_sapling_compiles_nothing_new(two_saplings):
    """The density export runs A's programs (field with normals and colours, occupancy look-up) for B, whose field
    has other scene constants, box and voxel count."""
    from sapling_jax.nerf.compile_log import CompileLog

    runs, _ = two_saplings
    logs, clouds = [], []
    for name in ("a", "b"):
        res = runs[name][2]
        with CompileLog() as log:
            clouds.append(density_cloud(res.model, res.params, res.grid, res.scene, voxel=0.04,
                                        opacity_threshold=-1.0, chunk=4096))  # every occupied voxel (10 steps)
        logs.append(log)
    assert logs[0].count("compile", "jit(_density_normal_color)") == 1 and len(clouds[0]) > 0, logs[0].seconds()
    assert logs[0].count("compile", "jit(lookup)") == 1
    assert logs[1].count("compile") == 0 and logs[1].count("trace") == 0, logs[1].seconds()
    lo, hi = runs["b"][2].scene.aabb
    assert len(clouds[1]) > 0 and np.all((clouds[1].xyz >= lo) & (clouds[1].xyz <= hi))


def test_padding_never_changes_the_math(two_saplings, tmp_path):
    """A trained without any padding (table rows = images, pixel arrays = pixels) gives the padded run's losses,
    parameters (the real table rows) and held-out render."""
    runs, _ = two_saplings
    frames, images, padded, view, _ = runs["a"]
    plain = train(frames, config(tmp_path, *SHARED, "nerf.model.image_bucket=1", "nerf.sampler.pad_rays=false"),
                  tmp_path, images=images)
    assert plain.params["params"]["appearance"].shape == (15, 4)
    assert padded.params["params"]["appearance"].shape == (16, 4)
    np.testing.assert_array_equal(np.asarray(padded.params["params"]["appearance"][15:]), 0.0)
    for key in ("loss", "psnr", "samples_per_ray"):
        np.testing.assert_allclose([h[key] for h in padded.history], [h[key] for h in plain.history], rtol=1e-5)
    pp, pq = padded.params["params"], plain.params["params"]
    np.testing.assert_allclose(np.asarray(pp["appearance"][:15]), np.asarray(pq["appearance"]), rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(np.asarray(pp["hash_tables"]), np.asarray(pq["hash_tables"]), rtol=1e-4, atol=1e-7)
    np.testing.assert_array_equal(np.asarray(padded.grid.bitfield), np.asarray(plain.grid.bitfield))
    T = frames.T_frame_cam[0]
    ref = render_camera_rays(plain.model, plain.params, T[:3, :3], T[:3, 3], pixel_directions(frames.cameras[0]),
                             plain.grid, plain.scene.eval_render())
    np.testing.assert_allclose(view["rgb"], ref["rgb"], atol=1e-5)
