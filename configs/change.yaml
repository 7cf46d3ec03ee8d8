# sapling-jax change before=CLOUD after=CLOUD out=DIR [before_traits=DIR after_traits=DIR]: register on stem + ground,
#   distances, lost/new branches, trait deltas and the KDE Jensen-Shannon distance -> change.json, change-<name>.png
#   (before red, after yellow). *_traits: the traits stage's out= folder of that cloud (reused, not re-measured).
defaults:
  - pipeline/stage@_here_
  - traits: default
  - _self_

before: ???
after: ???
before_traits: null   # traits stage folder of the before cloud (traits.json + skeleton-<name>.pcd); null: measure
after_traits: null
name: null            # file name tag (default: <before stem>-<after stem>)
progress: false
change:
  stem_radius_m: 0.04       # stable part: points this close to the stem skeleton (order 0) ...
  ground_band_m: 0.03       # ... or this close above the ground
  icp_max_distance_m: 0.05
  icp_iterations: 50
  icp_min_gain: 0.1         # ICP is kept only where it lowers the stable-part RMSE of the identity by 10 %
  icp_max_rotation_deg: 5.0 # yaw about a stem on flat ground is unobservable: above this, translation-only ICP
  match_tol_m: 0.03         # a skeleton node is matched when the other cloud has a point this close
  min_branch_m: 0.08        # a lost subtree of unmatched nodes shorter than this is noise
