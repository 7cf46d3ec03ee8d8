# sapling-jax compare cloud=CLOUD reference=CLOUD out=DIR: accuracy, completeness, F-score at 1/2/5/10 cm and
#   chamfer in the sapling box, and the traits of both side by side -> compare.json, compare-<name>.png.
defaults:
  - pipeline/stage@_here_
  - traits: default
  - _self_

cloud: ???            # e.g. the NeRF export
reference: ???        # e.g. the TLS scan of the same sapling
name: null
box: null             # [[xmin, ymin, zmin], [xmax, ymax, zmax]]; null: the cloud's bounding box + margin
margin_m: 0.05
keep_labels: null     # e.g. [0, 1]: keep only wood/leaf points of labelled clouds (drops TLS ground)
thresholds_m: [0.01, 0.02, 0.05, 0.10]
traits_enabled: true  # false: geometry metrics only
cloud_traits: null    # traits.json of the cloud as compared (its traits stage): not measured again
reference_traits: null  # traits.json of the reference (run: the TLS, measured once per sapling)
progress: false
