"""Data parallelism over the ray batch: the loss and every parameter gradient of one training step on two
(forced host) devices equal those of the plain single-device step, computed in this process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
from hydra import compose, initialize_config_dir

from sapling_jax.io import CameraModel, Frames
from sapling_jax.nerf.data import build_rays
from sapling_jax.nerf.field import init_field
from sapling_jax.nerf.occupancy import init_grid
from sapling_jax.nerf.parallel import batch_mesh
from sapling_jax.nerf.poses import FixedPoses
from sapling_jax.nerf.scene import scene_setup
from sapling_jax.nerf.train import _device_rays, make_loss_fn
from tests.conftest import look_at

REPO = Path(__file__).resolve().parents[1]
MAX_RAYS, N_STEPS = 256, 64


def _views(n: int = 6, size: int = 16) -> tuple[Frames, list[np.ndarray]]:
    """Cameras on a circle looking at the origin; images of a smooth colour ramp (any target will do)."""
    cam = CameraModel(size, size, 1.1 * size, 1.1 * size, size / 2, size / 2)
    poses, images = [], []
    for i in range(n):
        a = 2 * np.pi * i / n
        poses.append(look_at(1.6 * np.array([np.cos(a), np.sin(a), 0.3])))
        v, u = np.mgrid[0:size, 0:size] / size
        images.append(np.stack([u, v, np.full_like(u, i / n)], -1).astype(np.float32))
    return Frames([f"{i}.png" for i in range(n)], [cam] * n, np.stack(poses),
                  aabb=np.array([[-0.5] * 3, [0.5] * 3])), images


def loss_and_grads(mesh) -> dict[str, np.ndarray]:
    """Loss, sample count and flattened parameter gradients of one step (every ray active and, with a
    budget of ``R·S`` samples, no ray cut by a device's share of it)."""
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose("train", overrides=[
            "nerf=cpu", "data.path=unused", "out=unused", "nerf.model.grid.n_levels=4",
            "nerf.model.grid.log2_table=10", "nerf.model.grid.finest_cell=0", "nerf.model.grid.max_resolution=32",
            "nerf.model.density_hidden=16", "nerf.model.color_hidden=16", "nerf.model.appearance_dim=4",
            "nerf.model.density_bias=1.0", "nerf.model.background=random", f"nerf.sampler.n_steps={N_STEPS}",
            f"nerf.sampler.sample_budget={MAX_RAYS * N_STEPS}", "nerf.loss.distortion=0.01",
            "nerf.loss.opacity=0.01"])
    frames, images = _views()
    rays = build_rays(frames, images)
    scene = scene_setup(cfg.nerf, frames.aabb, len(frames))
    model, params = init_field(jax.random.PRNGKey(3), scene.field)
    poses = FixedPoses()
    pose_params = poses.init(frames)
    loss_fn = make_loss_fn(model, scene, poses, cfg.nerf.loss, len(rays.rgb), MAX_RAYS, mesh)
    grad_fn = jax.jit(jax.value_and_grad(loss_fn, argnums=0, has_aux=True))
    (loss, aux), grads = grad_fn(params, pose_params, init_grid(16), _device_rays(rays), jax.random.PRNGKey(5), 0,
                                 MAX_RAYS)
    flat = {jax.tree_util.keystr(p): np.asarray(g) for p, g in jax.tree_util.tree_flatten_with_path(grads)[0]}
    return {"loss": np.asarray(loss), "n_valid": np.asarray(aux["n_valid"]),
            "n_complete": np.asarray(aux["n_complete"]), **flat}


def _two_device_worker(out: str) -> None:
    mesh = batch_mesh()
    assert mesh is not None and mesh.size == 2, jax.devices()
    np.savez(out, **loss_and_grads(mesh))


def test_two_devices_give_the_single_device_loss_and_gradients(tmp_path):
    out = tmp_path / "two.npz"
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    code = f"from tests.test_nerf_parallel import _two_device_worker; _two_device_worker({str(out)!r})"
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    two = dict(np.load(out))
    one = loss_and_grads(None)
    assert set(two) == set(one)
    assert int(two["n_complete"]) == MAX_RAYS and int(one["n_valid"]) > MAX_RAYS * 10  # a real, untruncated batch
    assert int(two["n_valid"]) == int(one["n_valid"])
    np.testing.assert_allclose(two["loss"], one["loss"], rtol=1e-5)
    for k in one:
        if k.startswith("["):
            scale = max(float(np.abs(one[k]).max()), 1e-12)
            assert scale > 1e-9, f"{k}: zero gradient, the test would not see a difference"
            np.testing.assert_allclose(two[k], one[k], rtol=1e-4, atol=1e-5 * scale, err_msg=k)


def test_one_device_has_no_mesh():
    assert batch_mesh(jax.devices()[:1]) is None
