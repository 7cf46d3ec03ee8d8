# sapling-jax domes sessions=[DIR,...] out=DIR [merge=DIR] [georef=DIR/georef.json] [saplings=PATH]
#   domes.json: per dome sapling_id, session, t_start_ns, t_end_ns, centre_M (M1 with merge=, else the
#   session's map), centre_E (+ epsg) with georef=, image list per camera; domes.png.
#   saplings=PATH: JSON list of {"id", "position_M": [x, y, z]} (or "position_E" with georef=); absent →
#   automatic detection (dwell + encircling + inward-looking cameras).
defaults:
  - pipeline/stage@_here_
  - slam/domes@domes: default
  - _self_

sessions: ???
merge: null
georef: null
saplings: null
