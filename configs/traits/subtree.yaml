# Traits with the terminal-subtree leaf rule (leaf = points on over-skeleton subtrees shorter than ℓ):
#   sapling-jax traits traits=subtree cloud=… out=…
# Measured on the synthetic saplings (summer): LWR within -21…-6 % of truth where the tip-radius rule
# gives ~0.05, wood F1 0.43–0.57 (tip rule ≤ 0.34); leaf-off (winter) clouds still get LWR ≈ 0.6–0.9.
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
  subtree_length_m: 0.2      # ℓ: a twig end at most this long (longest path to its tips) is leaf-bearing
  sweep_m: [0.05, 0.1, 0.15, 0.2, 0.25, 0.3]
profile:
  bandwidth_m: null
  n_samples: 200
  voxel_m: 0.02
