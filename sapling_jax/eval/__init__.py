"""Evaluation: trajectory metrics (ATE/RPE, here), image metrics and cloud metrics (own modules).

Only the light trajectory metrics are re-exported; import ``sapling_jax.eval.image_metrics`` or
``sapling_jax.eval.cloud_metrics`` explicitly (they pull in JAX / open3d).
"""

from sapling_jax.eval.trajectory_metrics import align_trajectory, associate_stamps, ate, rpe

__all__ = ["align_trajectory", "associate_stamps", "ate", "rpe"]
