# sapling-jax export run=DIR out=DIR: the trained field as a metric point cloud (cloud.ply + export.json)
defaults:
  - pipeline/stage@_here_
  - _self_
run: ???
data: null                # frames for depth back-projection; null = the run's data.path
method: depth             # depth (median-depth back-projection from the training views) | density | both
voxel: 0.004              # density sampling step (m)
jitter: false
opacity_threshold: 0.5    # 1 - exp(-sigma * voxel)
acc_threshold: 0.5        # depth back-projection: keep pixels with accumulation above this (ns-export 0.5; the median
                          #   depth needs A >= 0.5). nerf=cpu, 600 steps, s01: F@2cm vs true surface 0.83 vs 0.11 at 0.9
depth: median             # median (first surface, A >= 0.5) | normalised (where A/2 is reached: any acc_threshold,
                          #   sub-pixel twigs) | mean (expected depth D)
depth_stride: 2
multiview:                # depth: keep a point only where >= min_views other training views see a surface at its depth
  min_views: 0            # 0 = off. 3 at 600 steps: F@2cm vs true surface s01 0.827 vs 0.825, s02 0.42 vs 0.45
  tol: 0.01               # metres, plus one pixel's footprint at the point's distance
  window: 1               # pixel neighbourhood half-size of the look-up (thin branches narrower than a pixel)
  max_see_through: 1.0    # keep a point only where at most this fraction of the views observing it look past it
                          #   (space carving; tol as above); 1 = off
background_exit_gap: 0.2  # depth: drop pixels whose depth is within this ray length (m) of where the ray leaves the
                          #   marching box through a side face (the background painted on its far sides); 0 = off.
                          #   Demo (COLMAP poses) s01-07/s01-08/s02-07/s02-08, with floaters_above_eps 0.05: F@2cm vs
                          #   truth 0.37/0.67/0.43/0.21 -> 0.55/0.69/0.54/0.27, vs TLS 0.35/0.42/0.31/0.25 ->
                          #   0.44/0.43/0.34/0.30; true poses (600 steps) s01/s02 vs truth 0.82/0.45 -> 0.86/0.55, heights
                          #   unchanged, but vs TLS s01 0.61 -> 0.56: the ground ring at a tight box's sides goes too
outliers:
  k: 20
  std_ratio: 1.0          # <= 0 disables statistical outlier removal (demo s01: F@2cm 0.32 vs 0.27 at 2.0/A>0.5)
ground: null              # a LiDAR map in the run's frame (the merged map in M1): drop points under its ground
ground_tol: 0.05          # … by more than this (m)
ground_cell_m: 0.25       # ground grid cell (2nd-percentile height, then a 3x3 minimum)
floaters_above_eps: 0.05  # drop eps-graph components wholly above the largest one (a sheet on the box top); 0 = off.
                          #   0.05 (was 0.03): with the background gone the demo s02-08 crown is pieces 3-5 cm apart
                          #   (F@2cm vs truth 0.14 at 0.03, 0.27 at 0.05)
floaters_gap: 0.0         # ... starting more than this (m) above its top (the leader's tip is often a piece of its own)
floaters_box_top: false   # ... and every other component that reaches the box's top face (the background's fog)
sapling_component:        # above the ground (+ ground_band_m), keep only the eps-graph components coming within
  eps: 0.05               #   axis_radius_m of the box's vertical centre line (the stem: the dome is walked around it);
  axis_radius_m: 0.1      #   eps 0 = off. Ground: the LiDAR map's (ground=) or the cloud's own lower envelope.
  ground_band_m: 0.08     # Demo exports (/tmp/f18 at 7a1bd09) s01-07/s01-08/s02-07/s02-08, benchmarks/nerf_export.py:
                          #   F@2cm vs truth 0.73/0.68/0.60/0.44 -> 0.83/0.82/0.75/0.61, precision@5cm 0.68/0.63/0.58/
                          #   0.39 -> 0.87/0.88/0.85/0.68, recall unchanged, s01-08 height 0.822 -> 0.783 (true 0.800).
                          #   band 0.03: 0.83/0.82/0.79/0.44 — the LiDAR ground lies 2.5-3.7 cm under the NeRF's, whose
                          #   rough surface then joins the blobs to the stem (s02-08); 0.06-0.10 keep the same points
                          #   above 10 cm on all four.
earth: false              # also write cloud_earth.ply via T_E_frame (EPSG recorded)
normals: true
seed: 0
