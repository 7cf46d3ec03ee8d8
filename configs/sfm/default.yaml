# SfM + loose coupling settings (sapling_jax.sfm.pipeline.SfmConfig); CPU-bounded for a 2-core machine.
colmap:
  max_image_size: 640        # SIFT on images downscaled to this longer side (keypoints stay in full-res pixels)
  max_num_features: 2048
  num_threads: 2
  matchers: [sequential, spatial]   # spatial pairs by SLAM camera centres (reference mode: exhaustive instead)
  sequential_overlap: 10
  spatial_max_neighbors: 20
  spatial_max_distance_m: 5.0
  peak_threshold: 0.001      # SIFT contrast (COLMAP 0.0067): low-texture forest images need more features
  edge_threshold: 10.0
  first_octave: -1           # SIFT on the image upsampled 2x first (COLMAP default; small images need it)
  domain_size_pooling: false
  estimate_affine_shape: false
  max_ratio: 0.8             # Lowe's ratio test
  guided_matching: false
  ransac_max_trials: 10000
  min_num_inliers: 15
  init_min_num_inliers: 30   # COLMAP 100
  init_min_tri_angle_deg: 6.0   # COLMAP 16
  abs_pose_min_num_inliers: 12  # COLMAP 30
  abs_pose_min_inlier_ratio: 0.25
  max_reg_trials: 3
  relax_below_frac: 0.0      # > 0: fewer registered -> rerun with the ratio test at relaxed_max_ratio, keep the larger
  relaxed_max_ratio: 0.9     # model (plot small saplings: 73-85 -> 98-100 % registered, but the added images are
                             # Sim(3) outliers vs SLAM: 0-1 more kept per dome, 3x CPU; off)
  relaxed_ransac_max_trials: 1000
  max_H_inlier_ratio: 0.99   # COLMAP 0.8; pairs mostly on the ground plane stay calibrated
  refine_intrinsics: false   # calibration.yaml intrinsics are trusted
  min_model_size: 3
  seed: 0
interpolation: cubic         # SLAM positions between poses: cubic Hermite | linear (the chord shrinks a circled dome)
max_gap_s: 1.0              # an image needs bracketing SLAM poses at most this far apart (a SLAM outage otherwise)
min_images: 5
min_registered_frac: 0.5     # below: exit non-zero unless allow_partial
allow_partial: false
inlier_threshold_m: 0.1      # Umeyama inlier distance in map metres (null: inlier_threshold_rel x scene size)
inlier_threshold_rel: 0.05
ransac_iterations: 1000
mad_k: 3.0                   # then tighten the inlier distance to 3 x the MAD spread of the residuals (null: fixed)
min_spread: 0.01             # camera centres flatter than this (2nd/1st singular value) count as collinear
warn_rmse_m: 0.1
drop_outliers: true          # registered images that are Umeyama outliers are left out of transforms.json
aabb_margin_m: 0.05
