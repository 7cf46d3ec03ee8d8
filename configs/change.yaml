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
  stem_radius_m: 0.04       # stable part: points this close to the shared bole (order-0 nodes both skeletons agree on,
                            #   below the lower of the two lowest branch points) ...
  ground_band_m: 0.03       # ... or this close above the ground
  icp_max_distance_m: 0.05
  icp_iterations: 50
  icp_min_gain: 0.1         # ICP is kept only where it lowers the stable-part RMSE of the identity by 10 %
  icp_max_rotation_deg: 1.0 # yaw about a stem on flat ground is unobservable: above this, translation-only ICP
  cover_spacings: 3.0       # a wood point is covered when the other cloud has a point within 3 x its median spacing
  cover_radius_m: 0.03      # a skeleton node's evidence: the session's wood points within this radius ...
  min_wood_points: 5        # ... at least this many (fewer: no evidence, the node follows its parent; 3 let a
                            #   sparse twig tip of one half of a resampled cloud read as lost)
  min_uncovered_fraction: 0.5  # ... a node is missing when this share of them is uncovered
  min_missing_nodes: 2      # a lost subtree needs this many missing nodes ...
  min_branch_m: 0.08        # ... and this length (shorter: noise)
