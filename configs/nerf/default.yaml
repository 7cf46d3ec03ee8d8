# instant-ngp defaults (Müller et al. 2022) for one sapling's radiance field.
model:
  grid:
    n_levels: 16          # L
    n_features: 2         # F
    log2_table: 19        # T = 2^19
    base_resolution: 16   # N_min
    max_resolution: 2048  # N_max when finest_cell <= 0
    finest_cell: 0.0      # metres; > 0 sets N_max = grid side / finest_cell (scaled to the scene)
  density_hidden: 64
  density_layers: 1
  geo_features: 15
  color_hidden: 64
  color_layers: 2
  sh_degree: 4
  appearance_dim: 32      # per-image appearance embedding (0 = off); mean embedding at evaluation
  exposure: false         # per-image learned log-exposure
  image_bucket: 16        # per-image tables padded to a multiple of this many images (one shape, one compile, for
                          # saplings with 41 or 48 training images; padded rows are never used)
  density_bias: -1.0
  background: learned     # white | black | random (per ray, training) | learned (the forest behind)
  background_radius: 0.0  # learned background on a sphere of this radius (m) about the box centre; 0 = at infinity
  background_levels: 0    # > 0: a hash grid over that sphere (levels, 2 features) for the background's detail
  background_log2_table: 14
  background_resolution: 256
sampler:
  n_steps: 1024           # marching steps over the box diagonal (instant-ngp: sqrt(3)/1024)
  sample_budget: 262144   # 2^18 samples per step
  n_rays: 4096            # initial rays per batch, adapted between steps
  adapt_rays: true
  min_rays: 1024
  max_rays: 16384         # the ray arrays' static size (n_rays is traced: no recompiles)
  pad_rays: true          # training pixels padded to the next power of two (never drawn): one compiled step for
                          # saplings of similar image counts
  near_min: 0.05
  grid_margin: 0.0        # cube around the box: extra margin (fraction)
  march_scale: 1.0        # march a box this many times the sapling box (room for what lies around it; export stays inside)
  eval_chunk: 4096
  eval_budget: 262144      # samples per chunk of eval_chunk rays at inference
occupancy:
  resolution: 128
  start_step: 0
  warmup_steps: 256       # update every step before this
  update_every: 16
  n_cells: 524288         # refreshed cells per update (half uniform, half occupied)
  decay: 0.95
  threshold: 0.01         # optical thickness per step
optim:
  lr: 1.0e-2
  lr_final: 1.0e-3        # for schedule=exponential
  b1: 0.9
  b2: 0.99
  eps: 1.0e-15
  weight_decay: 1.0e-6    # L2 on MLP kernels only
  schedule: step          # step | exponential | constant
  decay_start: 20000
  decay_every: 10000
  decay_factor: 0.33
  warmup_steps: 0
  ema: 0.0                # > 0: EMA of weights used for inference (instant-ngp 0.95)
loss:
  photometric: huber      # huber | l2
  huber_delta: 0.1
  distortion: 0.0
  distortion_space: normalised  # normalised: on s = (t - t_near)/(t_far - t_near) of each ray's interval through the
                                # box (Mip-NeRF 360; one weight for every scene unit) | metric: on t (scene units)
  opacity: 0.0
  depth: 0.0              # per-pixel LiDAR depth |D - D_lidar| weight: the train stage projects the in-box returns of
                          # nerf.lidar.session into every training view (z-buffer); needs nerf.lidar.session
  lidar_free: 0.0         # LiDAR line-of-sight free space: weight before t_hit - eps -> 0 (nerf/lidar.py)
  lidar_termination: 0.0  # LiDAR termination: weight within +-eps of a return inside the box -> 1
lidar:                    # LiDAR beams of the dome's session (train stage; none when session is null: LLFF, real sets)
  session: null           # session folder: individual_clouds/cloud_<sec>_<nsec>.pcd (base frame), calibration.yaml
                          # meta.T_base_lidar (sensor mounting; identity when absent)
  trajectory: null        # T_frame_base of that session in the transforms' frame (the merged trajectory in M1);
                          # null = <session>/slam_poses.csv (right for a single session, whose map frame it is)
  margin_s: 2.0           # scans stamped in the transforms' [t_start_ns, t_end_ns] +- this margin
  batch: 1024             # beams drawn per step (static shape)
  budget: 32768           # samples for the batch's beams per step (density only; beams that overflow are masked)
  range_sigma: 0.01       # metres, the LiDAR's range noise (synth lidar.range_sigma_m)
  n_sigma: 3.0            # eps = sqrt((n_sigma range_sigma)^2 + occupancy cell^2)
