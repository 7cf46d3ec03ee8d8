# Dome detection (sapling_jax.slam.domes.DomeConfig).
max_radius_m: 4.0
min_tangential_speed_mps: 0.08
max_radial_ratio: 1.5
end_radial_ratio: 0.3   # trim the run's ends back to where the motion is mostly around the centre
max_refine_shift_m: 2.0
given_search_m: 3.0     # a given sapling position may be this far off (drift) from the dome it names
min_inward_cos: 0.7
min_winding_deg: 300.0
smooth_s: 1.0
max_gap_s: 1.0
window_s: 12.0
window_step_s: 2.0
merge_centres_m: 1.5
seed_winding_deg: 150.0
