# sapling-jax georef session=DIR [epsg=32630|enu] out=DIR
#   georef.json (epsg, T_E_M, rmse_m, median_m, n_fixes, n_inliers, yaw_deg), georef_residuals.csv,
#   trajectory_E.csv (VILENS layout, E coordinates), trajectory_E.geojson (lon/lat LineString), georef.png
defaults:
  - pipeline/stage@_here_
  - georef: default
  - _self_

session: ???
epsg: null        # shortcut for georef.epsg
