"""File formats of the field, read and written losslessly (int64 ns stamps, float64 poses, quaternion orders).

Every reader raises :class:`InputError` naming the file (and line) on bad input; every writer is atomic.

- trajectories — VILENS ``slam_poses.csv``, TUM (both ``qx qy qz qw``), KITTI: :func:`read_trajectory`,
  :func:`write_trajectory`; KITTI ``times.txt``: :func:`read_stamps`
- pose graphs — VILENS ``slam_pose_graph.g2o`` (``qx qy qz qw``, (t, R) information): :func:`read_pose_graph`
- clouds — ``.ply .pcd .xyz .las .laz`` (+ ``.e57`` read) (PCD ``VIEWPOINT`` is ``w`` first): :func:`read_cloud`,
  :func:`write_cloud`; a map's points over a box: :func:`read_map_near`
- posed images — nerfstudio ``transforms.json`` (OpenGL on disk, OpenCV in memory), LLFF ``poses_bounds.npy``
  ([down, right, back] columns), COLMAP models via pycolmap (``Rotation3d.quat`` is ``x y z w``)
- GNSS — ``gnss.csv`` and NMEA GGA/RMC (altitude above MSL): :func:`read_gnss`, :func:`write_gnss_csv`
- rig — ``calibration.yaml``: :func:`read_calibration`, :func:`write_calibration`
- images — ``<sec>.<nsec:09d>.jpg`` names ↔ ns, float RGB arrays: :func:`read_image`, :func:`write_image`
- a whole session folder in the lab layout: :func:`read_session`
"""

from .atomic import atomic_dir, atomic_path, jsonable, to_json, write_bytes, write_figure, write_json, write_text
from .calibration import read_calibration, write_calibration
from .cameras import CameraModel, RigCalibration
from .cloud import Cloud
from .cloud_files import read_cloud, read_map_near, write_cloud
from .colmap import read_colmap_cameras_bin, read_colmap_model, read_colmap_points3D_bin
from .errors import InputError, run_main
from .frames import Frames
from .g2o import read_pose_graph, write_pose_graph
from .gnss import GnssFixes, read_gnss_csv, write_gnss_csv
from .gnss_files import read_gnss
from .images import image_name_to_ns, ns_to_image_name, read_image, read_image_array, write_image
from .llff import read_llff
from .nerfstudio import opengl_to_opencv, read_transforms_json, write_transforms_json
from .nmea import read_nmea
from .pose_graph import PoseGraph, PoseGraphEdge, info_Rt_to_tR, info_tR_to_Rt
from .session import Session, read_session, scan_file_name, scan_name_to_ns
from .stamps import ns_to_seconds_text, seconds_text_to_ns
from .trajectory import (
    Trajectory,
    read_kitti,
    read_stamps,
    read_trajectory,
    read_tum,
    read_vilens_csv,
    session_pose_id,
    split_pose_id,
    write_trajectory,
)

__all__ = [
    "CameraModel", "Cloud", "Frames", "GnssFixes", "InputError", "PoseGraph", "PoseGraphEdge",
    "RigCalibration", "Session", "Trajectory", "atomic_dir", "atomic_path", "image_name_to_ns",
    "info_Rt_to_tR", "info_tR_to_Rt", "jsonable", "ns_to_image_name", "ns_to_seconds_text",
    "opengl_to_opencv", "read_calibration", "read_cloud", "read_colmap_cameras_bin", "read_colmap_model",
    "read_colmap_points3D_bin", "read_gnss", "read_gnss_csv", "read_image", "read_image_array", "read_kitti",
    "read_llff", "read_map_near", "read_nmea", "read_pose_graph", "read_session", "read_stamps", "read_trajectory",
    "read_transforms_json", "read_tum", "read_vilens_csv", "run_main", "scan_file_name", "scan_name_to_ns",
    "seconds_text_to_ns", "session_pose_id", "split_pose_id", "to_json", "write_bytes", "write_calibration",
    "write_cloud", "write_figure", "write_gnss_csv", "write_image", "write_json", "write_pose_graph", "write_text",
    "write_trajectory", "write_transforms_json",
]
