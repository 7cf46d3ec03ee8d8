# Loose coupling (the paper): poses fixed at the Umeyama-aligned SfM poses N(S0 · z_k); nothing learned.
defaults:
  - joint
  - _self_
mode: loose
learn_sim3: false
learn_delta: false
