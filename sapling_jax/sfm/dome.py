"""Dome geometry from camera poses alone: where the cameras look, who sees it, the box around it."""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry import interpolate_poses, nearest_point_to_lines
from sapling_jax.io.cameras import CameraModel
from sapling_jax.io.trajectory import Trajectory


def in_view(T_M_cam: np.ndarray, cameras: list[CameraModel], p_M: np.ndarray, min_depth: float = 0.1) -> np.ndarray:
    """(N,) True where the point ``p_M`` projects inside the (pinhole) image of camera ``T_M_cam[i]``."""
    T_cam_M = np.linalg.inv(T_M_cam)
    pc = T_cam_M[:, :3, :3] @ np.asarray(p_M, dtype=np.float64) + T_cam_M[:, :3, 3]
    ok = np.isfinite(pc).all(axis=1) & (pc[:, 2] > min_depth)
    z = np.where(ok, pc[:, 2], 1.0)
    u = np.array([c.fx for c in cameras]) * pc[:, 0] / z + np.array([c.cx for c in cameras])
    v = np.array([c.fy for c in cameras]) * pc[:, 1] / z + np.array([c.cy for c in cameras])
    w, h = np.array([c.width for c in cameras]), np.array([c.height for c in cameras])
    return ok & (u >= 0) & (u < w) & (v >= 0) & (v < h)


def dome_centre(T_M_cam: np.ndarray, scale_m: float = 0.2, iterations: int = 20) -> np.ndarray:
    """The point the cameras look at: robust (Cauchy, scale ``scale_m``) intersection of the optical axes
    (:func:`~sapling_jax.geometry.nearest_point_to_lines`) from the cameras' centroid, so the rays of
    cameras that look past the object (side cameras of a rig) lose weight."""
    c = T_M_cam[:, :3, 3]
    return nearest_point_to_lines(c, T_M_cam[:, :3, 2], scale_m, iterations, start=c.mean(0))  # OpenCV +z axis


def visible_column(T_M_cam: np.ndarray, cameras: list[CameraModel], xy: np.ndarray, z_range: tuple[float, float],
                   min_view_frac: float = 0.25, step_m: float = 0.02) -> tuple[float, float] | None:
    """``(z_lo, z_hi)`` of the vertical line through ``xy`` that at least ``min_view_frac`` of the cameras see.

    This is the part of the dome's volume a radiance field can be fitted to: a point seen by too few
    views is not constrained. None when no height in ``z_range`` is seen by enough cameras.
    """
    zs = np.arange(z_range[0], z_range[1] + 0.5 * step_m, step_m)
    frac = np.array([in_view(T_M_cam, cameras, np.array([xy[0], xy[1], z])).mean() for z in zs])
    seen = zs[frac >= min_view_frac]
    return (float(seen.min()), float(seen.max())) if len(seen) else None


def object_aabb(points: np.ndarray, T_M_cam: np.ndarray, cameras: list[CameraModel], margin: float,
                min_view_frac: float = 0.25) -> np.ndarray:
    """(2, 3) box around what the dome's cameras look at.

    Horizontally: the sparse points inside the camera ring (within 0.75 × the median horizontal camera
    radius ``r`` of the cameras' centroid ``c0``), 2–98th percentile. Vertically: from the ground (the
    points' 2nd percentile) up to the higher of the points' 98th percentile and the top of the
    :func:`visible_column` above ``c0``. SfM triangulates few points on foliage — nine in ten points
    inside a ring are ground — so point percentiles alone cut the crown of a tall sapling off; the
    view frusta do not. Grown by ``margin``. With fewer than 20 points inside the ring the box is the
    disc of radius 0.75 r around ``c0`` over the visible column within ``c0_z ± 2 r``.
    """
    centres = T_M_cam[:, :3, 3]
    c0 = centres.mean(0)
    r = float(np.median(np.linalg.norm(centres[:, :2] - c0[:2], axis=1)))
    inside = points[np.linalg.norm(points[:, :2] - c0[:2], axis=1) < 0.75 * r] if len(points) else points
    if len(inside) >= 20:
        lo, hi = np.percentile(inside, 2, axis=0), np.percentile(inside, 98, axis=0)
        column = visible_column(T_M_cam, cameras, c0[:2], (float(lo[2]), float(c0[2] + 2 * r)), min_view_frac)
        if column is not None:
            hi[2] = max(hi[2], column[1])
    else:
        column = visible_column(T_M_cam, cameras, c0[:2], (float(c0[2] - 2 * r), float(c0[2] + 2 * r)), min_view_frac)
        z_lo, z_hi = column if column is not None else (centres[:, 2].min(), centres[:, 2].max())
        lo = np.array([c0[0] - 0.75 * r, c0[1] - 0.75 * r, z_lo])
        hi = np.array([c0[0] + 0.75 * r, c0[1] + 0.75 * r, z_hi])
    return np.stack([lo - margin, hi + margin])


def scans_in_map(t_scan_ns: np.ndarray, scans_base: list[np.ndarray], trajectory: Trajectory,
                 max_gap_ns: int) -> np.ndarray:
    """(N, 3) LiDAR points of the scans in the trajectory's map frame, ``p^M = T_M_base(t) p^base``.

    Scans whose stamp has no pose within ``max_gap_ns`` are skipped. The dome's box without COLMAP takes
    its ground from these (the view frusta alone reach far below the ground).
    """
    T, valid = interpolate_poses(trajectory.t_ns, trajectory.T, np.asarray(t_scan_ns, np.int64), max_gap_ns=max_gap_ns)
    parts = [np.asarray(xyz, np.float64) @ T[i, :3, :3].T + T[i, :3, 3]
             for i, xyz in enumerate(scans_base) if valid[i] and len(xyz)]
    return np.concatenate(parts) if parts else np.zeros((0, 3))
