# Demo world: two saplings revisited in July and August (one branch broken), 192×144 images, ≥ 40 dome views each.
name: demo
earth: {lat: 51.7733, lon: -1.3380, alt: 120.0, epsg: 32630}   # Wytham Woods, UK
plot: {size_m: 28.0, row_margin_m: 3.0, cell_m: 0.75, relief_m: 0.6, row_spacing_m: 10.0,
       n_trees: 10, n_clutter: 14, crown_clusters: 60}
saplings:
  heights_m: [0.8, 1.4]
  species: [broadleaf]
  cloud_density_per_m2: 20000
sessions:
  - {name: "2026-07", season: summer, start_utc: "2026-07-14T10:00:00", sun_elevation_deg: 52, sun_azimuth_deg: 150}
  - {name: "2026-08", season: late_summer, start_utc: "2026-08-18T14:00:00", sun_elevation_deg: 40, sun_azimuth_deg: 215}
walk:
  rate_hz: 10
  walk_speed: 0.9
  dome_speed: 0.4
  hold_height_m: 1.3
  dome_radii_m: [1.0, 1.2, 1.45]
  dome_heights_m: [-0.3, 0.15, 0.6]
  dome_min_height_m: 0.3   # lowest camera height in a dome, above the ground
  walk_pitch_deg: 12.0
camera: {width: 192, height: 144, hfov_deg: 90.0, walk_hz: 0.25, dome_hz: 0.8, noise_sigma: 0.01, exposure_sigma: 0.08,
         exposure: 1.0, blur_samples: 1, exposure_time_s: 0.008, gt_renders: dome}
slam: {rate_hz: 2.0, cloud_every: 6, scale_error: 0.006, yaw_bias_deg_per_m: 0.015, tilt_bias_deg_per_m: 0.002,
       rw_sigma_t_m: 0.002, rw_sigma_r_deg: 0.02, pose_sigma_t_m: 0.004, pose_sigma_r_deg: 0.05}
lidar: {columns: 300, min_range_m: 0.3, max_range_m: 60.0, range_sigma_m: 0.01, dropout: 0.02,
        T_base_lidar_xyz: [0.0, 0.0, 0.12]}
gnss: {rate_hz: 2.0, sigma_open_m: 1.2, sigma_canopy_m: 1.2, tau_s: 20.0, white_m: 0.3, vertical_factor: 1.6,
       p_drop: 0.02, p_drop_canopy: 0.35, p_outlier: 0.01, outlier_m: 20.0, lever_arm_m: [0.0, 0.0, 0.25], sky_rays: 48}
tls: {enabled: true, stations: 3, distance_m: 3.5, height_m: 1.6, angular_step_deg: 0.15, footprint_rays: 7,
      divergence_mrad: 0.3, exit_diameter_m: 0.0035, range_sigma_m: 0.002, min_energy: 0.3, max_range_m: 30.0}
