# sapling-jax ablation -m coupling=loose,joint,slam_only noise=exact,colmap seed=0,1,2 out=DIR [world=DIR]
# Loose vs joint coupling on the synthetic world; each job writes out/<n>/ablation.json, the multirun's end
# writes out/ablation.{csv,md,tex,png} (mean ± std over seeds). `collect=DIR` only rebuilds the table of DIR.
# Defaults: the demo preset's sapling s01 (192×144 images, fx 96 px: 1 px ≈ 1.25 cm at the dome's 1.2 m; 42 train /
# 6 held-out views) for 500 steps at the sampler sizes below.
# CPU-sized sweep (issue 7 table, 2.8 min CPU a job; 14 min wall with 3 jobs on the 2 cores shared by ~5 engineers):
# train.max_steps=600 nerf.sampler.sample_budget=8192 nerf.sampler.max_rays=1024 eval.refine_steps=50
# eval.refine_rays=256 — training 62 s CPU, depth export 21 s (F@2cm vs the true surface ≈ 0.6), the rest test-pose
# refinement, renders and LPIPS.
defaults:
  - pipeline/stage@_here_
  - coupling: joint
  - nerf: cpu
  - _self_
world: null              # a synth output folder; null = synthesize `preset` into ${out}/world once
preset: demo
world_seed: 0
sapling: s01             # sapling id; null = the first with a dome
session: 2026-07         # session name; null = the first dome's
seed: 0                  # noise draw (shared by all couplings) and training seed
noise: colmap            # a key of noise_levels
noise_levels:
  exact: {slam_t_m: 0.0, slam_r_deg: 0.0, slam_drift_m: 0.0, sfm_t_m: 0.0, sfm_r_deg: 0.0,
          sim3_scale: 0.0, sim3_rot_deg: 0.0}
  # LiDAR-SLAM-like camera noise, a locally accurate SfM, and a deliberately wrong loose Sim(3) (3 %, 1°)
  realistic: {slam_t_m: 0.01, slam_r_deg: 0.3, slam_drift_m: 0.0, sfm_t_m: 0.003, sfm_r_deg: 0.2,
              sim3_scale: 0.03, sim3_rot_deg: 1.0}
  # the issue's scenario: realistic SLAM noise, the SfM's per-frame accuracy our COLMAP achieves on the demo domes
  # (shape error after the best Sim(3) to truth, 4 domes / 194 inlier frames: centre RMSE 0.97 cm = 0.56 cm per
  # axis, rotation RMS 0.25° = 0.14° per axis; per dome 0.72-1.48 cm, 0.21-0.33°) and a global SfM error ±3 % / 1°
  colmap: {slam_t_m: 0.01, slam_r_deg: 0.3, slam_drift_m: 0.0, sfm_t_m: 0.0056, sfm_r_deg: 0.14,
           sim3_scale: 0.03, sim3_rot_deg: 1.0}
  # as realistic with a poor SfM (1 cm, 1° per frame): what the per-frame corrections are for
  noisy_sfm: {slam_t_m: 0.01, slam_r_deg: 0.3, slam_drift_m: 0.0, sfm_t_m: 0.01, sfm_r_deg: 1.0,
              sim3_scale: 0.03, sim3_rot_deg: 1.0}
match_noise_model: true  # coupling σ's = the simulated noise (Σ_SLAM, σ_δ = SfM per-frame noise); false: coupling.*
collect: null            # DIR: only rebuild the table of the jobs below DIR
rescore: null            # DIR: recompute registration-only cloud metrics of the finished jobs below DIR
data:
  downscale: 1
  holdout_every: 8
  white_background: false
  aabb: null             # null = the transforms' sapling box
  box_scale: 0.5
nerf:                    # nerf=cpu, made smaller still: the ablation runs many cases on 2 shared cores
  sampler:
    sample_budget: 16384
    max_rays: 2048
train:
  max_steps: 500
  max_seconds: null
  seed: ${seed}
  fused_step: false
  log_every: 50
  checkpoint_every: 0
  val_every: 0
  val_downscale: 1
  tensorboard: false
  progress: true
resume: false
eval:
  refine_steps: 100      # test-pose refinement with the field frozen (same for every coupling)
  refine_lr: 3.0e-4
  refine_lr_final: 3.0e-5
  refine_rays: 512
  seed: 0
  lpips_net: alex
  export: depth          # as the export stage: median depth of the training views at the coupling's poses | density
  acc_threshold: 0.5     # depth: pixels with accumulation above this
  depth_stride: 2
  voxel: 0.01            # density: sampling step and cell opacity threshold
  opacity_threshold: 0.3
  outlier_k: 20          # statistical outlier removal (std_ratio <= 0: off), as export's outliers.*
  outlier_std: 1.0
  floaters_above_eps: 0.03  # drop the pieces floating above the crown (export's floaters_above_eps)
  crop_margin: 0.05      # exported points kept within the true sapling's bbox + this margin
  thresholds: [0.01, 0.02, 0.05]
hydra:
  callbacks:
    ablation_table:
      _target_: experiments.ablation_coupling.AblationTable
