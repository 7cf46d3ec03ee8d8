# Multi-session merging: mirrors sapling_jax.slam.merge.MergeConfig() (the source of truth; tests/test_slam_config.py
# checks they agree), tuned for a handheld LiDAR in a forest plot.
submap_neighbours: 2          # keyframe submap = scans i-n .. i+n by the session's odometry
submap_voxel_m: 0.1
scan_context: {rings: 20, sectors: 60, max_range_m: 40.0, z_offset_m: 2.0, n_candidates: 10, threshold: 0.3}
registration:
  voxel_m: 0.35               # loop translation error vs truth on demo 1.30 cm (0.25 m: 1.38 cm) at 0.6x the ICP time
  max_corr_m: 1.0
  fine_corr_m: 0.3
  method: point_to_plane      # point_to_plane | gicp
  icp_iterations: 30
  coarse_factors: [4.0, 2.0]
  ransac_iterations: 5000
  ransac_confidence: 0.999
  normal_knn: 30
  fpfh_radius_factor: 5.0
  seed: 0
  full_res_coarse_pass: false # the coarse levels suffice from the odometry / frame-hypothesis predictions
loops:
  query_stride: 1
  intra_session: true
  exclusion_s: 30.0
  intra_max_dist_m: 10.0
  min_fitness: 0.5            # open3d fitness = inlier ratio within fine_corr_m (higher is better)
  max_rmse_m: 0.2
  use_global: true            # FPFH + RANSAC when the Scan Context yaw start fails the gates
  consistency_m: 0.5
  consistency_deg: 3.0
  drift_per_m: 0.02
  drift_deg_per_m: 0.1
  min_cross_loops: 2
  max_candidates_per_pair: 50  # Scan Context candidates kept per session pair
  max_loops_per_pair: 30       # verification stops after this many accepted loops per pair (null: no cap) ...
  min_loop_spacing_m: 5.0      # ... and skips queries within max(this, walk / cap) of an accepted one
  proximity_m: 8.0             # candidates from the odometry / verified frame hypothesis within this distance
  intra_proximity_m: 15.0      # within a session: adjacent lawnmower rows (10 m apart) are loop candidates
sigma_rot_deg: 0.05
sigma_trans_m: 0.005
odometry_drift: 0.01
graph_max_corr_m: 0.3
edge_prune_threshold: 0.25
max_loop_residual_m: 0.3
max_loop_residual_deg: 2.0
rounds: 3
progress: true
metric_odometry:              # odometry from scan-to-scan ICP (sapling_jax.slam.odometry)
  enabled: true
  # calibrate: SLAM steps corrected by the bias fitted to all ICP steps | replace: the ICP steps are the edges.
  # plot preset merged keyframes RMSE: SLAM edges 16.8 cm, replace 7.0 cm, calibrate 3.0 cm; tiny 2.8 / - / 2.1 cm;
  # replace loses where single scans are sparse (tiny's 120 columns: 6.1 cm; HKU Livox: 10.7 vs 1.6 cm)
  mode: calibrate
  min_sigmas: 3.0             # a bias component is applied only if it exceeds this many standard errors
  max_range_m: 30.0
  registration:               # scan i+1 onto scan i: 0.9 m voxels at 0.9 m, then 0.3 m voxels at 0.1 m
    voxel_m: 0.3
    max_corr_m: 0.3
    fine_corr_m: 0.1
    method: point_to_plane
    icp_iterations: 30
    coarse_factors: [3.0]
    ransac_iterations: 5000   # (unused: the SLAM step is the start)
    ransac_confidence: 0.999
    normal_knn: 30
    fpfh_radius_factor: 5.0
    seed: 0
    full_res_coarse_pass: false
  min_fitness: 0.1            # inlier ratio within 0.1 m
  max_rmse_m: 0.08
  max_dev_m: 0.1              # an ICP step more than 0.1 m + 3 % of the step / 1° off the SLAM step is a failure
  max_dev_frac: 0.03
  max_dev_deg: 1.0
  information_scale: 1.0      # x open3d's ICP information (the loops' information is open3d's too)
