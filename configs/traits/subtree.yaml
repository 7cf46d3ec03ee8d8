# Traits with the terminal-subtree leaf rule (leaf = points on over-skeleton subtrees shorter than ℓ; ℓ grows
# with the plant: a fixed fraction of its measured height):
#   sapling-jax traits traits=subtree cloud=… out=…
# Measured on the synthetic saplings (summer): LWR within -21…-6 % of truth where the tip-radius rule
# gives ~0.05, wood F1 0.43–0.60 (tip rule ≤ 0.34); leaf-off (winter) saplings are detected by the bushiness check.
defaults:
  - skeleton@accurate: accurate
  - skeleton@segmentation: subtree
  - _self_

ground_z: null
height:
  spacing_factor: 10.0
  min_cluster: 10
pruning_curve_m: [0.0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.08, 0.12]
leaf:
  rule: subtree
  subtree_length_m: height   # ℓ in m, or "height": subtree_height_fraction x the measured height
  subtree_height_fraction: 0.24  # ℓ = 0.2 m on the demo truth s01 (0.84 m), calibrated there once
  min_bushiness: 1.6         # leaf-off below: terminal subtrees' median (edge length / reach); winter 1.3-1.4, summer 2.4-2.8
  sweep_m: [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.5, 1.0, 2.0, 3.0]
profile:
  bandwidth_m: null
  n_samples: 200
  voxel_m: 0.02
