# sapling-jax demo out=DIR — synthesise the `demo` world (2 sessions x 2 saplings) into out/world and run every
# level on it at a small resolution (2-core CPU budget: <= 15 min), then print where the report is.
defaults:
  - config
  # the terminal-subtree leaf rule: the default feature rule's model saw only synthetic truth clouds and on the
  # demo's TLS clouds gives LWR 51 / 29 (truth 6.7 / 5.3; subtree 3.3 / 4.7), which wrecks the NeRF-vs-TLS table
  - override traits: subtree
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
