"""The coupling inside the real trainer: photometric + tie gradients reach S and δ in ``train(..., coupling=)``."""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.coupling import CouplingConfig, JointCoupling
from sapling_jax.coupling.simulate import noisy_poses, perturb_sim3
from sapling_jax.geometry import sim3_inverse, sim3_matrix, so3_exp
from sapling_jax.nerf.train import train

sphere = pytest.importorskip("tests.test_nerf_train", reason="the NeRF engineer's analytic sphere scene")


def test_trainer_updates_the_coupling_parameters(tmp_path):
    """(That ``loose`` freezes them is checked on the optimiser itself in test_coupling.py.)"""
    frames = sphere.sphere_frames(tmp_path, n=8, size=24)
    T_M = frames.T_frame_cam.copy()
    T_M[:, :3, 3] += frames.offset
    rng = np.random.default_rng(0)
    S_true = sim3_matrix(0.4, so3_exp(np.array([0.1, -0.2, 0.3])), np.array([1.0, 2.0, 3.0]))
    z = sim3_inverse(S_true) @ T_M
    z[:, :3, :3] *= 0.4  # rigid SfM poses: rotation block without the scale 1/s
    S0 = perturb_sim3(S_true, T_M[:, :3, 3].mean(0), 0.03, 1.0, rng)
    cfg = CouplingConfig(mode="joint", max_steps=12, delay_frac=0.0, lr_sim3=1e-2, lr_delta=1e-3)
    coupling = JointCoupling(cfg, noisy_poses(T_M, 0.0, 0.0, rng), z, S0, names=frames.image_paths)
    run = tmp_path / "run"
    res = train(frames, sphere.config(run, "train.max_steps=12"), run, coupling=coupling)
    s = np.cbrt(np.linalg.det(coupling.S_M_F_learned(res.pose_params)[:3, :3]))
    delta = np.asarray(res.pose_params["delta"])
    # 12 Adam steps of 1e-2 on log_s move the 3 % wrong scale towards the truth (0.4), δ moves too
    err0 = abs(np.cbrt(np.linalg.det(S0[:3, :3])) / 0.4 - 1)
    assert abs(s / 0.4 - 1) < err0 - 0.02, (s, err0)
    assert np.abs(delta).max() > 1e-4
