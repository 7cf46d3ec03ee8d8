# sapling-jax train data=transforms.json out=DIR [nerf=cpu] [train.max_steps=...]
defaults:
  - pipeline/stage@_here_
  - nerf: default
  - coupling: loose
  - _self_
data:
  path: ???               # transforms.json, or an LLFF folder (poses_bounds.npy); `data=PATH` sets this
  downscale: 1
  holdout_every: 8        # every k-th image held out for evaluation (0 = none)
  white_background: false # RGBA images composited on white
  aabb: null              # [[min], [max]] local box; null = the transforms' aabb or one fitted to the cameras
  box_scale: 0.5          # fitted box half side / median camera distance
  slam: null              # SLAM camera poses for coupling=joint|slam_only; null = transforms_slam.json beside path
train:
  max_steps: 30000
  max_seconds: null       # stop at whichever of max_steps / max_seconds comes first (seconds after the first, compiling step)
  seed: 0
  fused_step: false       # one jitted grad+Adam step (slower on XLA:CPU)
  compile_cache: ~/.cache/sapling_jax/xla  # JAX persistent compilation cache (null = off)
  compile_cache_min_seconds: 0.0  # cache every compile (jax's default 1 s skips the occupancy update's ~0.5 s)
  log_every: 50
  checkpoint_every: 1000
  val_every: 2000
  val_downscale: 2
  tensorboard: true
  progress: true
resume: false
