# sapling-jax demo out=DIR — synthesise the `demo` world (2 sessions x 2 saplings) into out/world and run every
# level on it at a small resolution (2-core CPU budget: <= 15 min), then print where the report is.
defaults:
  - config
  # traits: the default (voxel feature wood model, configs/traits/default.yaml). The terminal-subtree rule
  # (traits=subtree), used here until session 7, is no closer on the NeRF exports (LWR -48/-47/-26/-39 % vs
  # -11/-31/-57/-68 %) and far off on the TLS clouds (LWR within 25 % on 2 / 8 vs 8 / 8; benchmarks/traits.py leafwood)
  - _self_

out: demo_out
plot: ${out}/world
preset: demo
seed: 0
sfm_mode: colmap
stage_overrides:
  georef: []
  merge: []
  domes: []
  sfm: []
  train: [train.max_seconds=65, train.max_steps=3000, train.val_every=0, train.checkpoint_every=500]
  eval: [orbit_frames=12]
  export: []
  traits: []
  change: []
  compare: []
traits:
  accurate:             # demo NeRF clouds, CPU per traits and bifurcations vs the default cap: s01-07 26.7 vs 45.2 s,
                        #   69 vs 139 (truth 30); s02-08 25.3 vs 45.5 s, 47 vs 127 (truth 45)
    max_points: 30000   # the accurate skeleton's voxel grows (8 mm -> ~18 mm) until at most this many are contracted
  segmentation:
    max_points: 30000   # the over-skeleton's voxel grows until at most this many points are contracted (CPU budget)
