# A small, fast variant for 2 CPU cores (~60-90 s per sapling on the demo dome).
defaults:
  - default
  - _self_
model:
  grid:
    n_levels: 12
    log2_table: 15
    finest_cell: 0.004
  density_hidden: 32
  color_hidden: 32
  appearance_dim: 8
  density_bias: -1.0      # demo s01, 75 s: F@2cm 0.55 vs 0.32 and accuracy 8.1 vs 10.9 cm against +1.0 (fog)
  # Background at infinity (direction only). The parallax background (background_radius 4.0, background_levels 8)
  # helps on true poses at 600 steps: s01 F@1/2/5cm 0.58/0.84/0.90 vs 0.57/0.82/0.93, thin-branch coverage 0.64 vs
  # 0.50, PSNR 20.95 vs 20.59; s02 0.31/0.48/0.58 vs 0.28/0.45/0.54. But in the demo (COLMAP poses, 65 s) it takes
  # the crown into the background: s01-07's export 3625 points reaching 0.22 m above the ground vs 10399 points and
  # 0.75 m without it (true height 0.84 m), though its held-out PSNR was 21.96 dB.
  background_radius: 0.0
  background_levels: 0
sampler:
  n_steps: 192
  sample_budget: 32768
  n_rays: 2048
  min_rays: 1024          # lets R drop so that all rays fit the budget while the grid is still dense
  max_rays: 4096
  eval_chunk: 4096
  eval_budget: 131072
occupancy:
  resolution: 64
  start_step: 16
  warmup_steps: 64
  update_every: 16
  n_cells: 32768
optim:
  schedule: exponential
  lr_final: 1.0e-3
loss:
  distortion: 0.005       # on the normalised ray distance s in [0, 1] (default.yaml distortion_space: normalised)
  # One weight for scenes in any unit (the old 0.01 was on t in scene units). True poses, 1000 steps, seed 0; held-out
  # PSNR, F@1/2/5cm vs the true surface, height (true 0.844 / 1.362 m), thin-branch coverage at 0 / old metric 0.01 /
  # 0.0025 / 0.005: s01-07 21.09 / 21.15 / 21.14 / 21.17 dB, F 0.58/0.84/0.93 / 0.67/0.90/0.98 / 0.68/0.91/0.97 /
  # 0.69/0.91/0.98, 0.91 / 0.89 / 0.90 / 0.88 m, coverage 0.65 / 0.63 / 0.65 / 0.66; s02-08 21.69 / 21.59 / 21.62 /
  # 21.59 dB, F 0.31/0.48/0.55 (fog: 58841 points, accuracy 24.8 cm) / 0 (sapling erased, 0.52 m) / 0.41/0.62/0.69 /
  # 0.47/0.75/0.86 (accuracy 8.5 cm), 1.32 / 0.52 / 1.32 / 1.32 m, coverage 0.45 / 0 / 0.40 / 0.32.
  # Real images, held-out PSNR / SSIM / LPIPS at 0 / 0.005 / 0.01 (the old metric 0.01: fern 16.19 / 0.31 / 0.73):
  # llff_fern ÷2, 1066 steps: 23.08 / 0.71 / 0.31, 22.74 / 0.70 / 0.32, 21.76 / 0.64 / 0.35; fruit_nerf ÷8, 1023
  # steps: 27.56 / 0.82 / 0.097, 27.39 / 0.82 / 0.075, 27.48 / 0.83 / 0.086.
  # LiDAR line-of-sight losses stay off (default.yaml: lidar_free = lidar_termination = 0). Demo, 1000 steps, seed 0,
  # nerf.lidar.batch 512 / budget 16384: free 0.001 took s01-07's fog out (height 1.03 -> 0.86 m, true 0.84; F@1/2/5cm
  # vs truth 0.41/0.58/0.63 -> 0.45/0.64/0.69) but erased the other saplings (s01-08 height 0.76 -> 0.14 m, s02-07
  # 1.11 -> 0.24, s02-08 1.14 -> 0.36; F@2cm -> 0.01/0/0): the beams pass between the thin branches, whose density
  # goes with the space around them. Free 0.1 emptied s01-07 (no export); + termination 0.01 left s02-08 0.10 m tall.
  # Step cost +24 to +46 % CPU (146-162 vs 111-119 ms/step).
