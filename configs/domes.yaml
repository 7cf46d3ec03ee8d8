# sapling-jax domes sessions=[DIR,...] out=DIR [merge=DIR] [georef_json=DIR/georef.json] [saplings=PATH]
#   domes.json: per dome sapling_id, session, t_start_ns, t_end_ns, centre_M (M1 with merge=, else the
#   session's map), centre_E (+ epsg) with georef_json=, image list per camera; domes.png.
#   saplings=PATH: JSON list of {"id", "position_M": [x, y, z]} (or "position_E" with georef_json=); absent →
#   automatic detection (dwell + encircling + inward-looking cameras).
defaults:
  - pipeline/stage@_here_
  - slam/domes@domes: default
  - _self_

sessions: ???
merge: null
georef_json: null   # georef.json or merged_georef.json: T_E_M for centre_E
saplings: null
