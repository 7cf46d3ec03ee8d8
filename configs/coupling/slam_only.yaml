# No SfM: the SLAM camera poses y_k = x_k T_base_cam (S = I, fixed), refined per frame by δ_k around them.
defaults:
  - joint
  - _self_
mode: slam_only
learn_sim3: false
learn_delta: true
