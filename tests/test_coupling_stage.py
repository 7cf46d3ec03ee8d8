"""The joint coupling in the train stage: matching SLAM poses, coupled poses of every frame (analytic), the
stage's inputs/errors and the run's ``coupling`` group reaching it (training through the stage:
test_coupling_train.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from sapling_jax.coupling import CouplingConfig
from sapling_jax.coupling.posed import absolute_poses, coupled_frames, coupling_summary, joint_from_frames, match_poses
from sapling_jax.geometry import so3_exp
from sapling_jax.io import InputError
from tests.test_coupling import dome, frames_for

REPO = Path(__file__).resolve().parents[1]
OFFSET = np.array([500.0, 300.0, 10.0])


def test_match_poses_by_path_then_unique_name():
    T = dome(6)
    frames = frames_for(T, OFFSET)
    other = frames_for(T[::-1], OFFSET + 1.0)  # reversed order, another offset
    other.image_paths = [Path("elsewhere") / p.name for p in frames.image_paths[::-1]]
    got, missing = match_poses(frames, other)
    assert missing == [] and np.allclose(got, T)
    other.image_paths[0] = Path("elsewhere/unknown.png")  # frames' last image has no pose now
    got, missing = match_poses(frames, other)
    assert missing == [frames.image_paths[-1].name] and np.isnan(got[-1]).all() and np.allclose(got[:-1], T[:-1])


def test_coupled_frames_follow_the_learned_similarity_analytically():
    """S = scale s and rotation R about the training cameras' centroid c (θ = (log s, φ, 0)), δ_k on the training
    frames: training centres ``c + s R (z_k − c) + R R_k ρ_k``, held-out centres ``c + s R (z_k − c)``."""
    T = dome(12)
    frames = frames_for(T, OFFSET)
    coupling = joint_from_frames(CouplingConfig(mode="joint"), frames, T)
    train = np.arange(0, 12, 2)
    coupling.init(frames.subset(train))
    s, phi = 1.02, np.array([0.0, 0.0, np.deg2rad(1.0)])
    delta = np.zeros((len(train), 6))
    delta[:, 0] = 0.01  # 1 cm along each training camera's x
    params = {"sim3": {"log_s": np.float32(np.log(s)), "phi": phi.astype(np.float32), "tau": np.zeros(3, np.float32)},
              "delta": delta.astype(np.float32)}
    out = absolute_poses(coupled_frames(coupling, params, frames))
    c = T[train, :3, 3].mean(axis=0)
    R = so3_exp(phi)
    expect = c + s * (T[:, :3, 3] - c) @ R.T
    expect[train] += 0.01 * (R @ T[train, :3, :3])[:, :, 0]
    assert np.abs(out[:, :3, 3] - expect).max() < 2e-5  # float32 on the device, metres
    assert np.abs(out[:, :3, :3] - R @ T[:, :3, :3]).max() < 1e-5
    summ = coupling_summary(coupling, params, T[train])
    assert summ["sim3_correction"]["scale"] == pytest.approx(s, abs=1e-6)
    assert summ["sim3_correction"]["rot_deg"] == pytest.approx(1.0, abs=1e-3)
    assert summ["slam_residual_before"]["centre_mean_m"] == pytest.approx(0.0, abs=1e-9)


def test_slam_only_holds_out_the_slam_poses():
    T = dome(8)
    frames = frames_for(T, OFFSET)
    y = T.copy()
    y[:, :3, 3] += 0.05  # SLAM 5 cm away from the loose poses
    coupling = joint_from_frames(CouplingConfig(mode="slam_only"), frames, y)
    coupling.init(frames.subset([0, 2, 4, 6]))
    params = {"sim3": {"log_s": np.float32(0), "phi": np.zeros(3, np.float32), "tau": np.zeros(3, np.float32)},
              "delta": np.zeros((4, 6), np.float32)}
    assert np.allclose(absolute_poses(coupled_frames(coupling, params, frames)), y, atol=1e-5)


def _train_cfg(*overrides):
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        return compose("train", overrides=["out=unused", *overrides])


def test_stage_needs_slam_poses_and_loose_needs_none(tmp_path):
    from experiments.train import load_coupling

    frames = frames_for(dome(6), OFFSET)
    data = tmp_path / "transforms.json"
    assert load_coupling(_train_cfg(f"data.path={data}"), frames) is None  # loose (the default): fixed poses
    with pytest.raises(InputError, match="transforms_slam.json.*coupling=joint needs the SLAM camera poses"):
        load_coupling(_train_cfg(f"data.path={data}", "coupling=joint"), frames)
    with pytest.raises(InputError, match="coupling.*coupling.kernel"):
        load_coupling(_train_cfg(f"data.path={data}", "coupling=joint", "coupling.kernel=bogus"), frames)


def test_run_coupling_group_reaches_the_train_stage():
    from sapling_jax.pipeline.run import compose_stage

    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        run_cfg = compose("config", overrides=["plot=unused", "out=unused", "coupling=joint"])
        assert compose("config", overrides=["plot=unused", "out=unused"]).coupling.mode == "loose"
        cfg = compose_stage("train", ["data.path=unused", "out=unused", "train.max_steps=55"], run_cfg)
    assert cfg.coupling.mode == "joint" and cfg.coupling.max_steps == 55
