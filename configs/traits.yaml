# sapling-jax traits cloud=PATH out=DIR [name=<sapling>] [traits.leaf.radius_m=data] [traits/skeleton@traits.accurate=…]
#   traits.json + skeleton/topology/leaf-nodes/leaf-region/rest-region files of the paper's pipeline + PNGs.
defaults:
  - pipeline/stage@_here_
  - traits: default
  - _self_

cloud: ???          # .ply .pcd .xyz .las .laz .e57
name: null          # file name tag (default: the cloud's file stem)
ground: null        # a LiDAR map in the cloud's frame: height above its ground at the stem (unless traits.ground_z)
centre_xy: null     # [x, y] the stem is looked for about with ground= (default: the cloud's box centre)
progress: true
