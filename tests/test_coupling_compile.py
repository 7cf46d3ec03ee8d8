"""The joint coupling's per-sapling arrays are data of the training step (``JointCoupling.device_data``): padding
them to the table rows changes no result, and a second sapling with the same config compiles nothing new."""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.coupling import CouplingConfig, JointCoupling
from sapling_jax.coupling.simulate import noisy_poses, perturb_sim3, random_sim3, sfm_from_truth
from sapling_jax.nerf.compile_log import CompileLog
from sapling_jax.nerf.train import train

sphere = pytest.importorskip("tests.test_nerf_train", reason="the NeRF engineer's analytic sphere scene")

STEPS = 8
CFG = ["nerf.model.appearance_dim=4", f"train.max_steps={STEPS}", "train.log_every=1", "nerf.occupancy.start_step=2",
       "nerf.occupancy.warmup_steps=4", "nerf.occupancy.update_every=2"]


def coupled(mode: str, n: int, seed: int):
    """The sphere seen by ``n`` cameras, SLAM poses ``y`` = truth + noise, SfM poses in a random similarity frame
    with noise and a 3 % / 1° wrong initial ``S0``; the frames carry the truth (the trainer renders the coupling's)."""
    frames, images = sphere._sphere_scene(n, [[-0.5] * 3, [0.5] * 3])
    rng = np.random.default_rng(seed)
    T = frames.T_frame_cam
    S = random_sim3(rng, t_scale=2.0)
    z = sfm_from_truth(T, S, 0.005, 0.2, rng)
    S0 = perturb_sim3(S, T[:, :3, 3].mean(0), 0.03, 1.0, rng)
    y = noisy_poses(T, 0.01, 0.3, rng)
    cfg = CouplingConfig(mode=mode, max_steps=STEPS, lr_sim3=1e-2, lr_delta=1e-3)
    return frames, images, JointCoupling(cfg, y, z, S0, names=frames.image_paths)


class Closed:
    """The same plug-in without ``device_data``: its arrays are constants compiled into the step, unpadded (the
    trainer's path for any plug-in, the reference)."""

    def __init__(self, c: JointCoupling):
        self.c = c

    def init(self, frames):
        return self.c.init(frames)

    def camera_poses(self, params, cam_idx):
        return self.c.camera_poses(params, cam_idx)

    def loss(self, params, step):
        return self.c.loss(params, step)

    def optimizer(self):
        return self.c.optimizer()

    def level_weights(self, step, n_levels):
        return self.c.level_weights(step, n_levels)


@pytest.fixture(scope="module")
def joint_runs(tmp_path_factory):
    """Scenes A (13 views) and B (9 views, other SfM/SLAM poses and S0) with joint coupling, trained in turn,
    compiles logged; both pad to 16 table rows and 16384 pixels."""
    root = tmp_path_factory.mktemp("joint")
    runs = {}
    for name, n, seed in (("a", 13, 0), ("b", 9, 1)):
        frames, images, c = coupled("joint", n, seed)
        with CompileLog() as log:
            res = train(frames, sphere.config(root / name, *CFG), root / name, coupling=c, images=images)
        runs[name] = (frames, images, res, log)
    return runs, root


def test_second_sapling_with_joint_coupling_compiles_nothing_new(joint_runs):
    runs, _ = joint_runs
    log_a, log_b = runs["a"][3], runs["b"][3]
    assert runs["a"][2].pose_params["delta"].shape == (13, 6) and runs["b"][2].pose_params["delta"].shape == (9, 6)
    for name in ("loss_fn", "apply_update", "occ_fn"):
        assert log_a.count("trace", name) >= 1, (name, log_a.seconds("trace"))  # A traced and compiled it
        assert log_a.count("compile", f"jit({name})") >= 1
        assert log_b.count("trace", name) == 0, (name, log_b.seconds("trace"))  # B reused A's program
        assert log_b.count("compile", f"jit({name})") == 0
    assert log_b.total("compile") < 0.2 * log_a.total("compile"), (log_a.total("compile"), log_b.seconds())


def test_padded_coupling_data_never_changes_the_math(joint_runs, tmp_path):
    """A with the coupling's arrays padded to the table rows as data (the run above) vs compiled in unpadded:
    the same losses, field, poses, learned S and correction δ."""
    runs, _ = joint_runs
    frames, images, padded, _ = runs["a"]
    c = coupled("joint", 13, 0)[2]
    plain = train(frames, sphere.config(tmp_path, *CFG), tmp_path, coupling=Closed(c), images=images)
    for key in ("loss", "loss_rgb", "psnr", "samples_per_ray"):
        np.testing.assert_allclose([h[key] for h in padded.history], [h[key] for h in plain.history], rtol=1e-6)
    assert padded.history[-1]["loss"] != padded.history[0]["loss"]
    np.testing.assert_allclose(np.asarray(padded.params["params"]["hash_tables"]),
                               np.asarray(plain.params["params"]["hash_tables"]), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(padded.pose_params["delta"]), np.asarray(plain.pose_params["delta"]),
                               rtol=1e-5, atol=1e-9)
    assert np.abs(np.asarray(plain.pose_params["delta"])).max() > 1e-6  # δ was learned, not left at 0
    for k in ("log_s", "phi", "tau"):
        np.testing.assert_allclose(np.asarray(padded.pose_params["sim3"][k]), np.asarray(plain.pose_params["sim3"][k]),
                                   rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(padded.coupling.T_M_cam(padded.pose_params), c.T_M_cam(plain.pose_params), atol=1e-6)


@pytest.mark.parametrize("mode", ["slam_only"])  # joint: the trained comparison above
def test_padded_rows_give_the_unpadded_loss_and_gradient(mode):
    """The plug-in alone: loss and gradient on padded parameters and data (real rows) are the unpadded ones, the
    padded rows of δ get exactly zero gradient (so Adam never moves them)."""
    import jax

    frames, _, c = coupled(mode, 6, 2)
    p = c.init(frames)
    rng = np.random.default_rng(3)
    p = {"sim3": {k: v + 1e-2 * rng.normal(size=v.shape).astype(np.float32) for k, v in p["sim3"].items()},
         "delta": p["delta"] + 1e-3 * rng.normal(size=p["delta"].shape).astype(np.float32)}
    pp, data = c.device_data(p, 16)
    assert pp["delta"].shape == (16, 6) and data["Rz"].shape == (16, 3, 3)
    loss, g = jax.jit(jax.value_and_grad(c.loss), static_argnums=1)(p, 0)
    loss_p, g_p = jax.jit(jax.value_and_grad(c.loss), static_argnums=1)(pp, 0, data)
    np.testing.assert_allclose(float(loss_p), float(loss), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(g_p["delta"][:6]), np.asarray(g["delta"]), rtol=1e-5, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(g_p["delta"][6:]), 0.0)
    for k in ("log_s", "phi", "tau"):
        np.testing.assert_allclose(np.asarray(g_p["sim3"][k]), np.asarray(g["sim3"][k]), rtol=1e-5, atol=1e-9)
    R, t = c.camera_poses(p, np.arange(6))
    Rp, tp = c.camera_poses(pp, np.arange(6), data)
    np.testing.assert_allclose(np.asarray(Rp), np.asarray(R), atol=1e-7)
    np.testing.assert_allclose(np.asarray(tp), np.asarray(t), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(c.trim(pp)["delta"]), np.asarray(p["delta"]))
