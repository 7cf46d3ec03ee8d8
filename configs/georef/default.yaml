# GNSS → map fit (sapling_jax.georef.GeorefConfig). E is UTM (auto zone) unless epsg is given ("enu": local plane).
epsg: null
association: interpolate   # interpolate (SLERP + linear to fix times) | nearest (the paper)
max_gap_s: 0.5
first_u: null              # paper: only the first u associations; null = all
lever_arm_base: [0.0, 0.0, 0.0]
robust: true               # RANSAC + Huber IRLS; false = the paper's plain least squares
ransac_threshold_m: 6.0
ransac_iterations: 500
huber_delta_m: 2.0
use_covariance: true
min_quality: 1
min_fixes: 10
min_baseline_m: 5.0
seed: 0
