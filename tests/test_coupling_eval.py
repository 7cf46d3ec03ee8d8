"""Ablation helpers: simulated inputs, pose / Sim(3) errors against analytic answers, the results table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sapling_jax.coupling import CouplingConfig
from sapling_jax.coupling.ablation import NoiseLevel, simulate
from sapling_jax.coupling.evaluate import pose_errors, rotation_angle_deg, sim3_errors
from sapling_jax.geometry import se3_exp, sim3_matrix, so3_exp


def ring(n: int = 16) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):
        a = 2 * np.pi * k / n
        T[k, :3, :3] = so3_exp(np.array([0.0, 0.0, a]))
        T[k, :3, 3] = [np.cos(a), np.sin(a), 0.3 * np.sin(3 * a)]
    return T


@pytest.mark.parametrize("angle", [0.0, 1e-6, 0.3, np.pi - 1e-6, np.pi])
def test_rotation_angle(angle):
    axis = np.array([0.2, -0.5, 0.84])
    R = so3_exp(angle * axis / np.linalg.norm(axis))
    assert float(rotation_angle_deg(R)) == pytest.approx(np.rad2deg(angle), abs=1e-6)


def test_pose_errors_analytic():
    T = ring()
    shifted = T.copy()
    shifted[:, :3, 3] += [0.03, 0.0, -0.04]  # 5 cm everywhere, removed by the alignment
    e = pose_errors(shifted, T)
    assert e["centre_mean_m"] == pytest.approx(0.05) and e["rot_mean_deg"] == pytest.approx(0.0, abs=1e-9)
    assert e["aligned_centre_rmse_m"] == pytest.approx(0.0, abs=1e-9) and e["align_scale"] == pytest.approx(1.0)
    S = sim3_matrix(1.02, so3_exp(np.array([0.0, np.deg2rad(1.0), 0.0])), np.array([0.1, 0.2, 0.3]))
    moved = S @ T
    moved[:, :3, :3] /= 1.02
    e = pose_errors(moved, T)
    assert e["rot_mean_deg"] == pytest.approx(1.0, abs=1e-9)
    assert e["aligned_rot_mean_deg"] == pytest.approx(0.0, abs=1e-7)
    assert e["align_scale"] == pytest.approx(1 / 1.02, rel=1e-9)
    assert e["aligned_centre_rmse_m"] == pytest.approx(0.0, abs=1e-9)


def test_sim3_errors_analytic():
    S_true = sim3_matrix(0.5, so3_exp(np.array([0.3, 0.2, 0.1])), np.array([1.0, 2.0, 3.0]))
    d = sim3_matrix(1.003, so3_exp(np.array([0.0, 0.0, np.deg2rad(0.4)])), np.array([0.01, 0.0, 0.0]))
    e = sim3_errors(S_true @ d, S_true)
    assert e["scale_err"] == pytest.approx(0.003, rel=1e-9)
    assert e["rot_err_deg"] == pytest.approx(0.4, rel=1e-9)
    assert e["trans_err_m"] == pytest.approx(0.01 * 0.5, rel=1e-9)  # F units × s_true = metres


def test_simulate_exact_and_perturbed():
    T = ring(20)
    train = np.arange(20)[np.arange(20) % 8 != 0]
    exact = simulate(T, train, NoiseLevel(), seed=3)
    np.testing.assert_allclose(exact.y, T, atol=1e-12)
    np.testing.assert_allclose(exact.S_umeyama, exact.S_true, atol=1e-9)
    np.testing.assert_allclose(exact.S0, exact.S_true, atol=1e-9)
    noise = NoiseLevel(slam_t_m=0.01, slam_r_deg=0.3, sfm_t_m=0.002, sfm_r_deg=0.1, sim3_scale=0.03, sim3_rot_deg=1.0)
    a, b = simulate(T, train, noise, seed=3), simulate(T, train, noise, seed=3)
    np.testing.assert_array_equal(a.y, b.y)  # the same draw for every coupling of a (noise, seed)
    assert not np.allclose(simulate(T, train, noise, seed=4).y, a.y)
    res = np.linalg.norm(a.y[:, :3, 3] - T[:, :3, 3], axis=1)
    assert 0.005 < res.mean() < 0.03  # ~ sqrt(3)·1 cm
    e = sim3_errors(a.S0, a.S_umeyama)
    assert abs(e["scale_err"]) == pytest.approx(0.03, rel=1e-9)
    assert e["rot_err_deg"] == pytest.approx(1.0, rel=1e-9)
    # the loose alignment of the unperturbed Umeyama is close to the truth
    assert abs(sim3_errors(a.S_umeyama, a.S_true)["scale_err"]) < 0.01
    # z is a rigid SfM pose set: S_true · z reproduces the SfM-noisy truth within the SfM noise
    P = a.S_true @ a.z
    P[:, :3, :3] /= np.cbrt(np.linalg.det(a.S_true[:3, :3]))
    assert np.abs(P[:, :3, 3] - T[:, :3, 3]).max() < 0.02


def test_collect_table(tmp_path):
    from experiments.ablation_coupling import collect

    for i, (mode, psnr) in enumerate([("loose", 20.0), ("loose", 22.0), ("joint", 23.0)]):
        d = tmp_path / str(i)
        d.mkdir()
        row = {"coupling": mode, "noise": "realistic", "seed": i, "psnr": psnr}
        (d / "ablation.json").write_text(json.dumps({"row": row}))
    paths = collect(tmp_path)
    md = (tmp_path / "ablation.md").read_text()
    assert {p.suffix for p in paths} == {".csv", ".md", ".tex"}
    assert "21 ± 1.4" in md and "23 ± 0" in md
    assert (tmp_path / "ablation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_delta_twist_round_trip():
    xi = np.array([0.01, 0.02, -0.01, 0.001, -0.002, 0.003])
    from sapling_jax.coupling.evaluate import relative_twist

    T = ring(3)
    np.testing.assert_allclose(relative_twist(T, T @ se3_exp(xi)), np.tile(xi, (3, 1)), atol=1e-12)


def test_colmap_level_reproduces_the_measured_sfm_accuracy_and_ties_joint_prior():
    """The `colmap` noise level's SfM has the shape error measured for our COLMAP on the demo domes (centre RMSE
    0.97 cm and rotation RMS 0.25° after the best Sim(3) to truth), and joint.yaml's δ prior is that accuracy."""
    from omegaconf import OmegaConf

    from sapling_jax.geometry import umeyama

    repo = Path(__file__).resolve().parents[1]
    abl = OmegaConf.load(repo / "configs" / "ablation_coupling.yaml")
    level = NoiseLevel(**OmegaConf.to_container(abl.noise_levels.colmap))
    T = ring(600)
    sim = simulate(T, np.arange(600), level, seed=0)
    R, t, s = umeyama(sim.z[:, :3, 3], T[:, :3, 3], with_scale=True)
    c = s * sim.z[:, :3, 3] @ R.T + t - T[:, :3, 3]
    rot = rotation_angle_deg(np.swapaxes(R @ sim.z[:, :3, :3], 1, 2) @ T[:, :3, :3])
    assert 100 * np.sqrt(np.mean(np.sum(c * c, axis=1))) == pytest.approx(0.97, rel=0.08)
    assert np.sqrt(np.mean(rot**2)) == pytest.approx(0.25, rel=0.08)
    # the global error of the scenario: ±3 % scale and 1° rotation on the loose Sim(3)
    e = sim3_errors(sim.S0, sim.S_umeyama)
    assert abs(e["scale_err"]) == pytest.approx(0.03, rel=1e-9) and e["rot_err_deg"] == pytest.approx(1.0, rel=1e-9)
    joint = OmegaConf.load(repo / "configs" / "coupling" / "joint.yaml")
    assert (joint.delta_sigma_t_m, joint.delta_sigma_r_deg) == (level.sfm_t_m, level.sfm_r_deg)
    assert (CouplingConfig().delta_sigma_t_m, CouplingConfig().delta_sigma_r_deg) == (level.sfm_t_m, level.sfm_r_deg)
