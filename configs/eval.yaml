# sapling-jax eval run=DIR [out=DIR]: render the held-out views of a trained run -> metrics.json
defaults:
  - pipeline/stage@_here_
  - _self_
run: ???
out: ${run}/eval
data: null                # transforms.json / LLFF folder; null = the run's data.path
lpips_net: alex           # alex | vgg
chunk: 4096
refine_poses: false       # optimise the test-view poses with the field frozen (fair joint-coupling eval)
refine_steps: 100
refine_lr: 1.0e-3
orbit_frames: 36
orbit_downscale: 2
hydra:
  sweep:                  # multirun (`eval -m run=A,B,…`): each job still writes into its own run's eval/ folder
    dir: ${oc.env:TMPDIR,/tmp}/sapling-jax-eval-multirun
    subdir: ${out}
