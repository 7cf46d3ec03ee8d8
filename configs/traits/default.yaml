# Trait extraction (sapling_jax.traits.measure.measure_traits). Leaf/wood: the project's feature rule
# (sapling_jax.traits.leafwood: ground plane set aside, P(wood) from geometric features in metric balls on a 5-40 mm
# voxel pyramid, so that truth, TLS and NeRF clouds look alike, with their extent and the path frequency along the voxel
# graph; a 2-stage MLP fitted once by `python benchmarks/traits.py fit --flow --extent --path-context --seasons summer
# late_summer winter --threshold-rule expected --gap-closing 0.8 0.16` on 48 generated saplings' truth clouds (leafy
# and bare) and TLS scans, configs/traits/wood/mixed_flow_extent_winter_path.yaml: its second stage reads the first
# one's P along the voxels' shortest paths to the stem base, gaps of up to 16 cm between wood voxels along them are
# closed, the leaf threshold is set per cloud from the expected leaf count Σ(1 − P); the previous default without the
# path context and gap closing: traits/wood@traits.leaf.model=mixed_flow_extent_winter (with gap closing only: add
# '+traits.leaf.model.gap_closing={p_wood:0.8,length_m:0.16}'); the same features without winter clouds and with one fixed threshold:
# traits/wood@traits.leaf.model=mixed_flow_extent; without the extent features =mixed_flow, without either =mixed);
# the older per-point logistic model: traits/wood@traits.leaf.model=demo_s01; the paper's tip-radius rule: traits=paper;
# terminal subtrees: traits=subtree.
defaults:
  - skeleton@accurate: accurate
  - skeleton@segmentation: subtree   # light over-skeleton: only the leaf-off (bare twigs) check uses it
  - wood@leaf.model: mixed_flow_extent_winter_path
  - _self_

ground_z: null               # ground height in the cloud's frame (plot map); null: the cloud's base
height:
  spacing_factor: 10.0       # outlier graph radius = factor x median nearest-neighbour spacing
  min_cluster: 10            # clusters smaller than this are outliers
pruning_curve_m: [0.0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.08, 0.12]
leaf:
  rule: features             # leaf = smoothed P(wood) <= threshold
  threshold: model           # "model": the model's threshold_rule (fixed, or per cloud: the expected leaf count)
  smooth_k: 8                # raw-point models (demo_s01): P(wood) averaged over the k nearest neighbours, smooth_rounds
                             # times; a voxel model (a voxel_m key) carries its own smooth_k / smooth_rounds
  smooth_rounds: 2
  # Leaf-off check: terminal subtrees of the light over-skeleton shorter than leaf_off_length_m whose median
  # bushiness (edge length / reach) is below min_bushiness are bare twigs: no leaf. Fixed 0.2 m (not a share of
  # the height: on a 2.5 m sapling that is whole branches, bushy even in winter). Measured at 0.2 m: broadleaf
  # winter 1.06-1.27, conifers (needles) 1.48-1.68, leafy broadleaf >= 1.93; the threshold sits in that gap.
  leaf_off_length_m: 0.2
  min_bushiness: 1.4
  sweep_m: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]   # thresholds on P(wood) in traits.json's sweep
profile:
  bandwidth_m: null          # null: Silverman's rule
  n_samples: 200
  voxel_m: 0.02
