# sapling-jax change before=CLOUD after=CLOUD out=DIR [before_traits=DIR after_traits=DIR] [before_views=JSON
#   after_views=JSON]: register on stem + ground,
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
before_views: null    # the before session's cameras (transforms.json): new parts they did not see are "not observed"
after_views: null     # the after session's cameras: lost parts they do not see are "not observed", not lost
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
  min_branch_m: 0.08        # ... and this length (shorter: noise) ...
  min_branch_noise: 4.0     # ... and at least this many cover distances (NeRF pairs: eps 3.3-6.3 cm -> 0.13-0.25 m)
  noise_factor: 2.0         # cover distance eps = max(cover_spacings x spacing, this x the pair's noise sigma: the
                            #   smaller median cloud-to-cloud distance; truth pairs 3.3-4.0 mm, NeRF pairs 17-31 mm)
  anchor_m: 0.1             # a new part's base must lie this close to the before session's sapling skeleton (0: off;
                            #   NeRF clutter beyond the crown has none: the demo s02 "new" parts 0.5-0.9 m out)
  ground_clear_m: 0.1       # skeleton nodes lower than this above the ground are ground/litter, never a change ...
  sapling_component: true   # ... and only the nodes joined to the bole above it are the sapling (not a neighbour
                            #   or the box's edge, which the NeRF reconstructs differently every session)
  drop_new_floaters: true   # a new part whose uncovered wood does not touch the tree's body within a link: floater
  min_views: 2              # with after_views= / before_views=: a node is observed when this many of the other
  view_max_range_m: 5.0     #   session's cameras have it in front, this close, inside the image (frustum) ...
  min_observed_fraction: 0.5  # ... and a part with fewer of its nodes observed is "not observed", not lost / new
