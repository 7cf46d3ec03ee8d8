"""Joint coupling of SfM and SLAM poses inside NeRF training (issue 7), as the trainer's pose plug-in.

``JointCoupling(CouplingConfig(mode=...), T_M_cam_slam, T_F_cam, S_M_F)`` is passed as
``sapling_jax.nerf.train.train(..., coupling=...)``; :mod:`.posed` builds it for a posed capture (the
train stage: ``sapling-jax train data=… coupling=joint``, SLAM poses from sfm's ``transforms_slam.json``)
and writes every frame's coupled pose back; :mod:`.evaluate` measures pose errors after a Sim(3)
alignment to truth (test poses are refined with the field frozen by ``nerf.pose_refine.refine_poses``).
The plug-in's ``level_weights`` fades the hash levels in coarse-to-fine (BARF) while poses are learned.
"""

from sapling_jax.coupling.joint import MODES, CouplingConfig, JointCoupling
from sapling_jax.coupling.schedule import c2f_feature_weights, c2f_level_weights, pose_lr_schedule
from sapling_jax.coupling.sim3_param import sim3_apply_params, sim3_params_matrix, sim3_params_zero, sim3_split
from sapling_jax.coupling.tie import delta_prior, robust_kernel, tie_loss, tie_residuals

__all__ = ["MODES", "CouplingConfig", "JointCoupling", "c2f_feature_weights", "c2f_level_weights",
           "delta_prior", "pose_lr_schedule", "robust_kernel", "sim3_apply_params", "sim3_params_matrix",
           "sim3_params_zero", "sim3_split", "tie_loss", "tie_residuals"]
