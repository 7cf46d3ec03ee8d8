# sapling-jax synth preset=<tiny|demo|plot> out=DIR seed=0
defaults:
  - pipeline/stage@_here_
  - _self_
preset: tiny
seed: 0
