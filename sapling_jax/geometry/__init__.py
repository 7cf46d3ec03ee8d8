"""Geometry core in numpy float64: SO(3)/SE(3)/Sim(3), quaternions, pose interpolation, Umeyama.

Poses are ``T_a_b`` (4×4, maps frame-b points into frame a); twists are ``(rho, phi)`` translation
first, Sim(3) tangents ``(rho, phi, sigma)`` with ``s = e^sigma``. JAX versions (jit/grad-safe) live in
:mod:`sapling_jax.geometry.lie_jax` and are not imported here, so numpy users do not pay for JAX.
Knows no files.
"""

from sapling_jax.geometry.ground import GroundGrid, LocalGround, ground_at_stem, ground_grid, local_ground, stem_base
from sapling_jax.geometry.interpolate import interpolate_poses
from sapling_jax.geometry.lines import nearest_point_to_lines
from sapling_jax.geometry.quaternion import (
    R_to_quat_wxyz,
    R_to_quat_xyzw,
    quat_canonical_xyzw,
    quat_multiply_xyzw,
    quat_normalize,
    quat_wxyz_to_R,
    quat_xyzw_to_R,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)
from sapling_jax.geometry.se3 import (
    make_T,
    se3_adjoint,
    se3_compose,
    se3_exp,
    se3_hat,
    se3_inverse,
    se3_log,
    se3_transform_points,
)
from sapling_jax.geometry.sim3 import (
    sim3_adjoint,
    sim3_decompose,
    sim3_exp,
    sim3_inverse,
    sim3_log,
    sim3_matrix,
    sim3_transform_points,
    sim3_W,
)
from sapling_jax.geometry.so3 import (
    hat,
    so3_angle,
    so3_exp,
    so3_left_jacobian,
    so3_left_jacobian_inv,
    so3_log,
    so3_project,
    vee,
)
from sapling_jax.geometry.umeyama import DegenerateError, robust_umeyama, umeyama

__all__ = [
    "DegenerateError",
    "GroundGrid",
    "LocalGround",
    "R_to_quat_wxyz",
    "R_to_quat_xyzw",
    "ground_at_stem",
    "ground_grid",
    "hat",
    "interpolate_poses",
    "local_ground",
    "make_T",
    "nearest_point_to_lines",
    "quat_canonical_xyzw",
    "quat_multiply_xyzw",
    "quat_normalize",
    "quat_wxyz_to_R",
    "quat_xyzw_to_R",
    "robust_umeyama",
    "se3_adjoint",
    "se3_compose",
    "se3_exp",
    "se3_hat",
    "se3_inverse",
    "se3_log",
    "se3_transform_points",
    "sim3_W",
    "sim3_adjoint",
    "sim3_decompose",
    "sim3_exp",
    "sim3_inverse",
    "sim3_log",
    "sim3_matrix",
    "sim3_transform_points",
    "so3_angle",
    "so3_exp",
    "so3_left_jacobian",
    "so3_left_jacobian_inv",
    "so3_log",
    "so3_project",
    "stem_base",
    "umeyama",
    "vee",
    "wxyz_to_xyzw",
    "xyzw_to_wxyz",
]
