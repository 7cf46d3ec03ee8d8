# sapling-jax sfm: COLMAP on a dome + Umeyama Sim(3) into the map frame (loose coupling).
#   dome mode:      sapling-jax sfm domes=PLOT/ground_truth/domes.json dome=<sapling_id> [session=<id>] out=DIR
#                   (or session=PLOT/sessions/<id> t_start_ns=… t_end_ns=…; trajectory=… overrides slam_poses.csv)
#   reference mode: sapling-jax sfm images=DIR reference=transforms.json out=DIR
#   no COLMAP:      add mode=slam (SLAM camera poses straight into transforms.json)
defaults:
  - pipeline/stage@_here_
  - sfm: default
  - _self_

mode: colmap          # colmap | slam
domes: null           # domes.json (list of {sapling_id, session, t_start_ns, t_end_ns})
dome: null            # sapling id (or list index) in domes.json
plot: null            # plot root holding sessions/<id>/ (default: two levels above domes.json)
session: null         # session id (with domes) or session folder (with t_start_ns/t_end_ns)
t_start_ns: null
t_end_ns: null
cams: null            # rig cameras to use (e.g. [cam0]); default all
centre: auto          # [x, y, z] in the map frame: keep images whose SLAM camera sees it; auto: the dome's centre_M
                      # if domes.json has one, else where the SLAM cameras' optical axes meet; null: keep all
trajectory: null      # T_M_base trajectory to align to (e.g. the merged map M1); default the session's SLAM poses
georef_json: null     # optional georef.json / merged_georef.json (T_E_M 4x4 + epsg), recorded in transforms.json
images: null          # reference mode: folder of images
reference: null       # reference mode: transforms.json with the reference poses
keep_work: false      # keep the COLMAP database and raw models under out/colmap_work
