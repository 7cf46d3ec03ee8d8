# sapling-jax run plot=DIR out=DIR — every level for one plot (the Hydra root config).
#   georef → merge → domes → sfm → train → eval → export → traits → change → compare (TLS) → tables/report.
# The groups below override the same group of every stage's own config, e.g. `nerf.train.max_steps=500`
# or `nerf=default` reaches every sapling; `stage_overrides.<stage>=[k=v, …]` targets one stage.
defaults:
  - pipeline/stage@_here_
  - georef: default
  - sfm: default
  - nerf: cpu
  - coupling: loose
  - traits: default
  - _self_

plot: ???             # a plot folder: sessions/<id>/… (DESIGN.md layout); tls/<sapling>.las optional
force: false          # recompute every stage even when its outputs match its config
sessions: null        # restrict to these session ids
saplings: null        # restrict to these sapling ids
sfm_mode: colmap      # colmap (SfM + Umeyama, loose coupling) | slam (SLAM camera poses, no COLMAP)
compare_tls: true     # compare each NeRF cloud with plot/tls/<id>.* when present
link_radius_m: 1.0    # automatic domes of different sessions closer than this are one sapling
tls_column:           # a sapling's TLS traits: measured once, in this column about its first dome centre (M1)
  half_width_m: 0.8
  height_m: 2.5        # above the lowest TLS point in the column (the ground)
sapling_positions: null  # optional JSON list of {"id", "position_M": [x, y, z]} (M1) instead of automatic domes
stage_overrides:      # extra overrides per stage, e.g. 'stage_overrides.train=["train.max_steps=300"]'
  georef: []
  merge: []
  domes: []
  sfm: []
  train: []
  eval: []
  export: []
  traits: []
  change: []
  compare: []
