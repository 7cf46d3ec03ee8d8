"""The coupling inside the real trainer, through the train stage: ``sapling-jax train coupling=joint`` on a
capture whose loose poses carry a known 3 % scale / 1° error and whose SLAM poses are the truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from sapling_jax.coupling.posed import absolute_poses
from sapling_jax.coupling.simulate import perturb_sim3
from sapling_jax.geometry import sim3_decompose
from sapling_jax.io import read_transforms_json, write_transforms_json

sphere = pytest.importorskip("tests.test_nerf_train", reason="the NeRF engineer's analytic sphere scene")


def test_train_stage_joint_moves_the_poses_towards_slam(tmp_path):
    """(That ``loose`` freezes the poses is checked on the optimiser itself in test_coupling.py.)"""
    from experiments.train import _app

    data = tmp_path / "data"
    truth = sphere.sphere_frames(data, n=8, size=24)
    T_true = absolute_poses(truth)
    S_err = perturb_sim3(np.eye(4), T_true[:, :3, 3].mean(0), 0.03, 1.0, np.random.default_rng(0))
    s_err, R_err, _ = sim3_decompose(S_err)
    loose = truth.subset(np.arange(len(truth)))
    T_loose = S_err @ T_true
    T_loose[:, :3, :3] = R_err @ T_true[:, :3, :3]  # N(S·T): rigid camera poses
    T_loose[:, :3, 3] -= loose.offset
    loose.T_frame_cam = T_loose
    write_transforms_json(data / "transforms.json", loose)
    write_transforms_json(data / "transforms_slam.json", truth)
    run = tmp_path / "run"
    cfg = sphere.config(run, "train.max_steps=12", f"data.path={data / 'transforms.json'}", "data.holdout_every=4",
                        "coupling=joint", "coupling.delay_frac=0", "coupling.lr_sim3=1e-2", "coupling.lr_delta=1e-3")
    _app().run(cfg, run)

    summ = json.loads((run / "coupling.json").read_text())
    s_total = summ["sim3_correction"]["scale"] * s_err  # learned correction ∘ the error, vs the truth (1)
    assert abs(s_total - 1) < abs(s_err - 1) - 0.02, (s_err, s_total)
    assert summ["slam_residual_after"]["centre_mean_m"] < 0.5 * summ["slam_residual_before"]["centre_mean_m"]
    assert summ["delta_norm_mean"]["t_m"] > 1e-5
    # every frame (held-out ones at N(S·z)) is written at its coupled pose, and the run's data points at them
    coupled = read_transforms_json(run / "transforms.json")
    assert [p.name for p in coupled.image_paths] == [p.name for p in truth.image_paths]
    err_in = np.linalg.norm(absolute_poses(loose)[:, :3, 3] - T_true[:, :3, 3], axis=1)
    err_out = np.linalg.norm(absolute_poses(coupled)[:, :3, 3] - T_true[:, :3, 3], axis=1)
    held_out = np.arange(0, 8, 4)
    assert np.all(err_out[held_out] < 0.6 * err_in[held_out]), (err_in, err_out)
    saved = OmegaConf.load(run / "config.yaml")
    assert saved.data.path == str(run / "transforms.json")
    assert saved.data.input_path == str(data / "transforms.json")
