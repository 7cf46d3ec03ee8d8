"""Joint coupling told the sensors' noise model fuses SfM and SLAM per frame (pose-only, vs truth and the
inverse-variance answer): what the ablation's ``match_noise_model`` relies on."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import optax
import pytest
from test_coupling import dome, frames_for

from sapling_jax.coupling import CouplingConfig, JointCoupling
from sapling_jax.coupling.ablation import NoiseLevel, matched_config, simulate
from sapling_jax.coupling.evaluate import pose_errors

REALISTIC = NoiseLevel(slam_t_m=0.01, slam_r_deg=0.3, sfm_t_m=0.003, sfm_r_deg=0.2, sim3_scale=0.03, sim3_rot_deg=1.0)
NOISY_SFM = dataclasses.replace(REALISTIC, sfm_t_m=0.01, sfm_r_deg=1.0)


def test_matched_config_takes_the_noise_model():
    joint = matched_config(CouplingConfig(mode="joint"), REALISTIC)
    assert (joint.slam_sigma_t_m, joint.slam_sigma_r_deg) == (0.01, 0.3)
    assert (joint.delta_sigma_t_m, joint.delta_sigma_r_deg) == (0.003, 0.2)  # δ corrects the SfM pose
    slam = matched_config(CouplingConfig(mode="slam_only"), REALISTIC)
    assert (slam.delta_sigma_t_m, slam.delta_sigma_r_deg) == (0.01, 0.3)  # δ corrects the SLAM pose
    exact = matched_config(CouplingConfig(mode="joint"), NoiseLevel(), floor_t_m=1e-3, floor_r_deg=0.05)
    assert (exact.slam_sigma_t_m, exact.delta_sigma_r_deg) == (1e-3, 0.05)
    assert exact.lr_delta == CouplingConfig().lr_delta  # nothing else changes


def fit(cfg: CouplingConfig, T_true: np.ndarray, noise: NoiseLevel, seed: int, steps: int = 600) -> dict:
    """Tie + prior alone (no images) from the case's perturbed loose start; errors vs truth."""
    sim = simulate(T_true, np.arange(len(T_true)), noise, seed)
    c = JointCoupling(dataclasses.replace(cfg, max_steps=steps, delay_frac=0.0, lr_sim3=3e-3, lr_sim3_final=1e-4,
                                          lr_delta=2e-3, lr_delta_final=1e-4), sim.y, sim.z, sim.S0)
    params = c.init(frames_for(c.initial_poses(sim.z), np.array([500.0, 300.0, 10.0])))
    tx = c.optimizer()

    @jax.jit
    def step(p, s, k):
        u, s = tx.update(jax.grad(c.loss)(p, k), s, p)
        return optax.apply_updates(p, u), s

    state = tx.init(params)
    for k in range(steps):
        params, state = step(params, state, k)
    return {"joint": pose_errors(c.T_M_cam(params), T_true), "loose": pose_errors(c.initial_poses(sim.z), T_true)}


@pytest.mark.parametrize("noise", [REALISTIC, NOISY_SFM], ids=["realistic", "noisy_sfm"])
def test_matched_sigmas_reach_the_fused_per_frame_accuracy(noise):
    """Per frame, the MAP of two independent Gaussian estimates has ``σ_f = (σ_SfM⁻² + σ_SLAM⁻²)^{-1/2}``
    per axis, so after a Sim(3) alignment the centre RMSE is ≈ √3·σ_f; a prior ``σ_δ = σ_SLAM`` instead
    (the old default) leaves the SfM's error and adds half of the SLAM's."""
    T_true = dome(30, seed=1)
    sig_f = 1.0 / np.sqrt(noise.sfm_t_m**-2 + noise.slam_t_m**-2)
    matched = fit(matched_config(CouplingConfig(mode="joint"), noise), T_true, noise, seed=2)
    m, lo = matched["joint"], matched["loose"]
    assert 0.6 * np.sqrt(3) * sig_f < m["aligned_centre_rmse_m"] < 1.3 * np.sqrt(3) * sig_f, m
    assert m["aligned_centre_rmse_m"] < 1.05 * lo["aligned_centre_rmse_m"]  # never worse than SfM alone
    # the global 3 % / 1° error is gone: absolute centre errors down to about the fused per-frame error
    assert lo["centre_mean_m"] > 0.02 and m["centre_mean_m"] < 1.3 * np.sqrt(3) * sig_f, (m, lo)
    if noise is REALISTIC:  # accurate SfM: the old prior drags it toward the 1 cm SLAM noise
        old = fit(CouplingConfig(mode="joint", delta_sigma_t_m=noise.slam_t_m, delta_sigma_r_deg=noise.slam_r_deg,
                                 slam_sigma_t_m=noise.slam_t_m, slam_sigma_r_deg=noise.slam_r_deg),
                  T_true, noise, seed=2)
        assert old["joint"]["aligned_centre_rmse_m"] > 1.4 * m["aligned_centre_rmse_m"]
    else:  # 1° SfM rotations: fused with the 0.3° SLAM ones
        sig_r = 1.0 / np.sqrt(noise.sfm_r_deg**-2 + noise.slam_r_deg**-2)
        assert m["aligned_rot_mean_deg"] < 1.3 * 1.6 * sig_r  # mean of a 3-D Gaussian angle ≈ 1.6 σ
        assert m["aligned_rot_mean_deg"] < 0.4 * lo["aligned_rot_mean_deg"]
