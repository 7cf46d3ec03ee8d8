# Traits with the paper's tip-radius leaf rule (leaf = points within r = 12 mm of a terminal node of the
# over-skeletonised graph):  sapling-jax traits traits=paper cloud=… out=…
# On the synthetic saplings the contraction pulls the leaves into the twigs: LWR ~0.05 where the truth is 4-8.
defaults:
  - skeleton@accurate: accurate
  - skeleton@segmentation: segmentation
  - _self_

ground_z: null               # ground height in the cloud's frame (plot map); null: the cloud's base
height:
  spacing_factor: 10.0       # outlier graph radius = factor x median nearest-neighbour spacing
  min_cluster: 10            # clusters smaller than this are outliers
pruning_curve_m: [0.0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.08, 0.12]
leaf:
  rule: tip-radius           # the paper's rule; "subtree": see traits/subtree.yaml
  radius_m: 0.012            # the paper's tip radius; "data" or null: data-derived (extent of each tip's points)
  extent_quantile: 0.9       # data radius: median over tips of this quantile of tip-to-point distances
  sweep_m: [0.004, 0.008, 0.012, 0.02, 0.03, 0.04, 0.06, 0.08, 0.12, 0.15]
profile:
  bandwidth_m: null          # null: Silverman's rule
  n_samples: 200
  voxel_m: 0.02
