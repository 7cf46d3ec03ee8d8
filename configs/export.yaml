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
acc_threshold: 0.9        # depth back-projection: keep pixels with accumulation above this (ns-export 0.5)
depth: median             # median (first surface) | mean (expected depth D)
depth_stride: 2
outliers:
  k: 20
  std_ratio: 1.0          # <= 0 disables statistical outlier removal (demo s01: F@2cm 0.32 vs 0.27 at 2.0/A>0.5)
earth: false              # also write cloud_earth.ply via T_E_frame (EPSG recorded)
normals: true
seed: 0
