# Plot world: a 60 × 60 m lawnmower walk, six saplings (0.55–2.6 m, one conifer), July / August / December revisits.
name: plot
earth: {lat: 51.7733, lon: -1.3380, alt: 120.0, epsg: 32630}   # Wytham Woods, UK
plot: {size_m: 60.0, row_margin_m: 3.0, cell_m: 0.75, relief_m: 1.2, row_spacing_m: 10.0,
       n_trees: 40, n_clutter: 60, crown_clusters: 70}
saplings:
  heights_m: [0.55, 0.7, 0.9, 1.2, 1.8, 2.6]
  species: [broadleaf, broadleaf, broadleaf, conifer, broadleaf, broadleaf]
  cloud_density_per_m2: 20000
sessions:
  - {name: "2026-07", season: summer, start_utc: "2026-07-14T10:00:00", sun_elevation_deg: 52, sun_azimuth_deg: 150}
  - {name: "2026-08", season: late_summer, start_utc: "2026-08-18T14:00:00", sun_elevation_deg: 40, sun_azimuth_deg: 215}
  - {name: "2026-12", season: winter, start_utc: "2026-12-09T11:30:00", sun_elevation_deg: 13, sun_azimuth_deg: 175,
     overcast: 0.4}
walk:
  rate_hz: 10
  walk_speed: 0.9
  dome_speed: 0.4
  hold_height_m: 1.3
  dome_radii_m: [1.0, 1.2, 1.45]
  dome_heights_m: [-0.3, 0.15, 0.6]
  dome_min_height_m: 0.3   # lowest camera height in a dome, above the ground
  walk_pitch_deg: 12.0
camera: {width: 192, height: 144, hfov_deg: 90.0, walk_hz: 0.2, dome_hz: 0.7, noise_sigma: 0.01, exposure_sigma: 0.08,
         exposure: 1.0, blur_samples: 1, exposure_time_s: 0.008, gt_renders: dome}
slam: {rate_hz: 1.0, cloud_every: 4, scale_error: 0.006, yaw_bias_deg_per_m: 0.015, tilt_bias_deg_per_m: 0.002,
       rw_sigma_t_m: 0.002, rw_sigma_r_deg: 0.02, pose_sigma_t_m: 0.004, pose_sigma_r_deg: 0.05}
lidar: {columns: 450, min_range_m: 0.3, max_range_m: 60.0, range_sigma_m: 0.01, dropout: 0.02,
        T_base_lidar_xyz: [0.0, 0.0, 0.12]}
gnss: {rate_hz: 2.0, sigma_open_m: 1.2, sigma_canopy_m: 1.2, tau_s: 20.0, white_m: 0.3, vertical_factor: 1.6,
       p_drop: 0.02, p_drop_canopy: 0.35, p_outlier: 0.01, outlier_m: 20.0, lever_arm_m: [0.0, 0.0, 0.25], sky_rays: 48}
tls: {enabled: true, stations: 4, distance_m: 4.0, height_m: 1.6, angular_step_deg: 0.1, footprint_rays: 7,
      divergence_mrad: 0.3, exit_diameter_m: 0.0035, range_sigma_m: 0.002, min_energy: 0.3, max_range_m: 30.0}
