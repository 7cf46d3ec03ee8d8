# sapling-jax merge sessions=[DIR,DIR,...] out=DIR [georef_map=true]
#   merged_poses.csv (VILENS, ids 1000·k + i, frame M1 = session 1's), merged_map.ply, merge.json, loops.csv,
#   merge.png; with georef_map=true also merged_georef.json (one T_E_M1 from every session's GNSS).
defaults:
  - pipeline/stage@_here_
  - slam: default
  - georef@georef_cfg: default
  - _self_

sessions: ???
map_voxel_m: 0.2
georef_map: false   # also fit one T_E_M1 from every session's GNSS (merged_georef.json)
