"""One case of the loose-vs-joint ablation, on containers: simulate poses, train, evaluate fairly.

A case is (coupling mode, noise level, seed) on one posed capture with true poses ``T_M_cam`` (the
synthetic world's truth; the map frame M is the world frame W). The simulated inputs depend only on
(noise level, seed), never on the mode, so the modes are compared on the same draws:

1. SLAM camera poses ``y_k`` = truth × noise (:func:`.simulate.noisy_poses`);
2. SfM poses ``z_k`` in a random similarity frame with small relative noise;
3. the loose alignment ``S_U`` = Umeyama of the training centres ``z → y``, then deliberately perturbed
   (scale × (1 ± f), rotation α about the dome centre) into ``S0``, the start of every SfM-based mode.

Then the NeRF is trained with the mode's :class:`.JointCoupling` plug-in, the test views' poses are
refined with the field frozen (:func:`sapling_jax.nerf.pose_refine.refine_poses`), and PSNR/SSIM/LPIPS, pose errors
vs truth and the exported cloud's accuracy/completeness/F-score (in M, against the true surface, no re-alignment)
are measured.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sapling_jax.eval.cloud_metrics import compare_clouds
from sapling_jax.eval.image_metrics import Lpips, psnr, ssim
from sapling_jax.geometry import sim3_matrix, umeyama
from sapling_jax.io.frames import Frames

from .evaluate import pose_errors, registration_cloud_metrics, sim3_errors
from .joint import CouplingConfig, JointCoupling
from .simulate import noisy_poses, perturb_sim3, random_sim3, sfm_from_truth


@dataclass(frozen=True)
class NoiseLevel:
    """SLAM noise (per frame + drift), SfM relative noise, and the deliberate error of the loose Sim(3)."""

    slam_t_m: float = 0.0
    slam_r_deg: float = 0.0
    slam_drift_m: float = 0.0
    sfm_t_m: float = 0.0
    sfm_r_deg: float = 0.0
    sim3_scale: float = 0.0
    sim3_rot_deg: float = 0.0


@dataclass
class SimulatedPoses:
    """Everything a coupling may see (``y``, ``z``, ``S0``) and the truth it is scored against."""

    T_true: np.ndarray  # (N, 4, 4) T_M_cam
    y: np.ndarray       # SLAM camera poses, M
    z: np.ndarray       # SfM camera poses, F
    S_true: np.ndarray  # true T_M_F
    S_umeyama: np.ndarray
    S0: np.ndarray      # perturbed loose alignment


def simulate(T_true: np.ndarray, train: np.ndarray, noise: NoiseLevel, seed: int) -> SimulatedPoses:
    """The case's inputs from the true poses; the loose Umeyama uses the training frames only."""
    rng = np.random.default_rng([int(seed), 7])
    y = noisy_poses(T_true, noise.slam_t_m, noise.slam_r_deg, rng, noise.slam_drift_m)
    S_true = random_sim3(rng)
    z = sfm_from_truth(T_true, S_true, noise.sfm_t_m, noise.sfm_r_deg, rng)
    R, t, s = umeyama(z[train, :3, 3], y[train, :3, 3], with_scale=True)
    S_U = sim3_matrix(s, R, t)
    centre = y[train, :3, 3].mean(axis=0)
    S0 = perturb_sim3(S_U, centre, noise.sim3_scale, noise.sim3_rot_deg, rng)
    return SimulatedPoses(T_true, y, z, S_true, S_U, S0)


def matched_config(cfg: CouplingConfig, noise: NoiseLevel, floor_t_m: float = 1e-3,
                   floor_r_deg: float = 0.05) -> CouplingConfig:
    """``cfg`` told the simulated sensors' noise model: ``Σ_SLAM`` = the SLAM noise and ``σ_δ`` = the SfM
    per-frame noise (the SLAM noise in ``slam_only``, where δ corrects the SLAM pose), floored so that
    exact poses keep finite weights.

    Without the photometric term the corrections settle at the inverse-variance fusion of ``N(S·z_k)`` and
    ``y_k``; a ``σ_δ`` larger than the SfM's error pulls accurate SfM poses toward the noisier SLAM ones
    (``σ_δ = σ_SLAM`` moves them half way), which is what made joint's per-frame errors worse than loose's."""
    t_d, r_d = (noise.slam_t_m, noise.slam_r_deg) if cfg.mode == "slam_only" else (noise.sfm_t_m, noise.sfm_r_deg)
    return replace(cfg, slam_sigma_t_m=max(noise.slam_t_m, floor_t_m),
                   slam_sigma_r_deg=max(noise.slam_r_deg, floor_r_deg), delta_sigma_t_m=max(t_d, floor_t_m),
                   delta_sigma_r_deg=max(r_d, floor_r_deg))


def make_coupling(cfg: CouplingConfig, sim: SimulatedPoses, names: list[Path]) -> JointCoupling:
    if cfg.mode == "slam_only":
        return JointCoupling(cfg, sim.y, names=names)
    return JointCoupling(cfg, sim.y, sim.z, sim.S0, names=names)


def initial_poses(coupling: JointCoupling, sim: SimulatedPoses, idx: np.ndarray, S=None) -> np.ndarray:
    """The mode's own (un-refined) poses of frames ``idx`` in M: ``N(S·z)`` or the SLAM pose."""
    if coupling.cfg.mode == "slam_only":
        return sim.y[idx].copy()
    return coupling.initial_poses(sim.z[idx], S)


def image_metrics(renders: list[np.ndarray], truth: list[np.ndarray], lpips: Lpips) -> dict:
    p = [psnr(r, g) for r, g in zip(renders, truth, strict=True)]
    s = [ssim(r, g) for r, g in zip(renders, truth, strict=True)]
    lp = [lpips(r, g) for r, g in zip(renders, truth, strict=True)]
    return {"psnr": float(np.mean(p)), "ssim": float(np.mean(s)), "lpips": float(np.mean(lp)),
            "lpips_net": lpips.net, "per_image": {"psnr": p, "ssim": s, "lpips": lp}}


def render_views(result, T_local: np.ndarray, cameras) -> list[np.ndarray]:
    from sapling_jax.nerf.rays import pixel_directions
    from sapling_jax.nerf.renderer import render_camera_rays

    spec = result.scene.eval_render()
    out = []
    for T, cam in zip(T_local, cameras, strict=True):
        r = render_camera_rays(result.model, result.params, T[:3, :3], T[:3, 3], pixel_directions(cam),
                               result.grid, spec, image_idx=-1)
        out.append(np.clip(r["rgb"].reshape(cam.height, cam.width, 3), 0.0, 1.0))
    return out


def export_cloud(result, frames_train: Frames, T_M_cam: np.ndarray, eval_cfg):
    """The trained field as a cloud in local coordinates, the way the export stage makes it
    (``eval.export``: ``depth`` — median depth back-projected from the training views at the coupling's own
    poses ``T_M_cam``, ``A > acc_threshold`` — or ``density``), statistical outliers and the pieces floating
    above the crown removed (:func:`~sapling_jax.nerf.export.isolate_sapling`; ``sapling_component.eps`` > 0
    also drops the blobs beside it)."""
    from sapling_jax.nerf.export import density_cloud, depth_cloud, isolate_sapling, remove_outliers

    method = str(eval_cfg.get("export", "density"))
    if method == "depth":
        cloud = depth_cloud(result.model, result.params, result.grid, result.scene, frames_train.with_poses(T_M_cam),
                            float(eval_cfg.get("acc_threshold", 0.5)), int(eval_cfg.get("depth_stride", 2)))
    elif method == "density":
        cloud = density_cloud(result.model, result.params, result.grid, result.scene, float(eval_cfg.voxel),
                              float(eval_cfg.opacity_threshold))
    else:
        raise ValueError(f"eval.export {method!r}: expected depth or density")
    if float(eval_cfg.outlier_std) > 0 and len(cloud) > int(eval_cfg.outlier_k):
        cloud = remove_outliers(cloud, int(eval_cfg.outlier_k), float(eval_cfg.outlier_std))
    sc = eval_cfg.get("sapling_component") or {}
    return isolate_sapling(cloud, np.asarray(result.scene.aabb, np.float64), None,
                           float(eval_cfg.get("floaters_above_eps", 0.0)), component_eps=float(sc.get("eps", 0.0)),
                           axis_radius=float(sc.get("axis_radius_m", 0.1)), band=float(sc.get("ground_band_m", 0.08)))


def evaluate_case(result, coupling: JointCoupling, sim: SimulatedPoses, frames_test: Frames, test: np.ndarray,
                  train: np.ndarray, images_test: list[np.ndarray], ref_cloud_xyz: np.ndarray | None,
                  eval_cfg, frames_train: Frames | None = None) -> tuple[dict, list[np.ndarray]]:
    """Metrics of a trained case; ``frames_test`` has the (downscaled) test cameras, ``images_test`` the truth,
    ``frames_train`` the (downscaled) training cameras (needed by ``eval.export=depth``)."""
    from sapling_jax.nerf.export import to_frame
    from sapling_jax.nerf.pose_refine import refine_poses
    from sapling_jax.nerf.rays import pixel_directions

    out: dict = {}
    pp = result.pose_params
    T_train = coupling.T_M_cam(pp)
    out["train_pose"] = pose_errors(T_train, sim.T_true[train])
    if ref_cloud_xyz is not None:
        out["registration_cloud"] = registration_cloud_metrics(T_train, sim.T_true[train], ref_cloud_xyz,
                                                               tuple(eval_cfg.thresholds))
    if coupling.cfg.mode == "slam_only":
        out["sim3"] = {"scale_err": 1.0 / out["train_pose"]["align_scale"] - 1.0}
        S_final = None
    else:
        S_final = coupling.S_M_F_learned(pp)
        out["sim3"] = sim3_errors(S_final, sim.S_true)
    offset = frames_test.offset
    T0 = initial_poses(coupling, sim, test, S_final)
    T0_local = T0.copy()
    T0_local[:, :3, 3] -= offset
    d_cam = [pixel_directions(c) for c in frames_test.cameras]
    rgb = [im.reshape(-1, 3) for im in images_test]
    T_ref, _ = refine_poses(result.model, result.params, result.grid, result.scene.eval_render(), T0_local, d_cam,
                            rgb, int(eval_cfg.refine_steps), float(eval_cfg.refine_lr), float(eval_cfg.refine_lr_final),
                            int(eval_cfg.refine_rays), int(eval_cfg.seed))
    lp = Lpips(str(eval_cfg.lpips_net))
    renders0 = render_views(result, T0_local, frames_test.cameras)
    renders = render_views(result, T_ref, frames_test.cameras)
    out["test_unrefined"] = image_metrics(renders0, images_test, lp)
    out["test"] = image_metrics(renders, images_test, lp)
    T_ref_M = T_ref.copy()
    T_ref_M[:, :3, 3] += offset
    out["test_pose"] = pose_errors(T_ref_M, sim.T_true[test]) if len(test) >= 3 else {}
    if ref_cloud_xyz is not None:
        if frames_train is None and str(eval_cfg.get("export", "density")) == "depth":
            raise ValueError("eval.export=depth needs the training frames")
        cloud = to_frame(export_cloud(result, frames_train, T_train, eval_cfg), offset)
        out["n_export"] = len(cloud)
        lo, hi = ref_cloud_xyz.min(0) - float(eval_cfg.crop_margin), ref_cloud_xyz.max(0) + float(eval_cfg.crop_margin)
        keep = np.all((cloud.xyz >= lo) & (cloud.xyz <= hi), axis=1)
        out["cloud"] = (compare_clouds(cloud.xyz[keep], ref_cloud_xyz, tuple(eval_cfg.thresholds))
                        if keep.sum() > 0 else {"n_pred": 0})
        out["cloud_xyz"] = cloud.xyz[keep]
    return out, renders
