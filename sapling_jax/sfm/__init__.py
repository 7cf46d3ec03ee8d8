"""Structure from motion and loose coupling: COLMAP on each dome, Umeyama Sim(3) into the map frame.

``colmap`` runs pycolmap (``run_colmap`` → :class:`SfmModel` in the SfM frame ``F``), ``associate`` finds
the SLAM camera pose of every image, ``dome`` finds what the cameras look at, ``align`` fits and applies
``S_M_F``, ``pipeline`` chains them
(``run_dome``, ``run_reference``, ``slam_frames`` → :class:`SfmResult`) and ``plot`` draws the dome.
"""

from sapling_jax.sfm.align import Alignment, align_to_slam, apply_to_poses, rotation_errors_deg, scene_extent
from sapling_jax.sfm.associate import slam_camera_poses
from sapling_jax.sfm.colmap import ColmapOptions, SfmModel, aligned_reconstruction, run_colmap
from sapling_jax.sfm.dome import dome_centre, in_view, object_aabb
from sapling_jax.sfm.pipeline import SfmConfig, SfmResult, run_dome, run_reference, slam_frames

__all__ = [
    "Alignment", "ColmapOptions", "SfmConfig", "SfmModel", "SfmResult", "align_to_slam", "aligned_reconstruction",
    "apply_to_poses", "dome_centre", "in_view", "object_aabb", "rotation_errors_deg", "run_colmap", "run_dome",
    "run_reference", "scene_extent", "slam_camera_poses", "slam_frames",
]
