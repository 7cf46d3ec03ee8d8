"""Dome geometry from camera poses alone: where the cameras look, who sees it, the box around it."""

from __future__ import annotations

import numpy as np

from sapling_jax.io.cameras import CameraModel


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
    """The point the cameras look at: robust least-squares intersection of the optical axes.

    Minimises ``Σ ρ(‖(I − d_i d_iᵀ)(p − c_i)‖)`` with Cauchy ``ρ`` of scale ``scale_m`` by IRLS from the
    centroid, so the rays of cameras that look past the object (side cameras of a rig) lose weight.
    """
    c = T_M_cam[:, :3, 3]
    d = T_M_cam[:, :3, 2]  # OpenCV optical axis (+z) in the map
    P = np.eye(3) - d[:, :, None] * d[:, None, :]
    p = c.mean(0)
    for _ in range(iterations):
        r = np.linalg.norm(np.einsum("nij,nj->ni", P, p - c), axis=1)
        w = 1.0 / (1.0 + (r / scale_m) ** 2)
        A = np.einsum("n,nij->ij", w, P)
        b = np.einsum("n,nij,nj->i", w, P, c)
        if np.linalg.cond(A) > 1e8:  # parallel rays: no intersection
            break
        p = np.linalg.solve(A, b)
    return p


def object_aabb(points: np.ndarray, centres: np.ndarray, margin: float) -> np.ndarray:
    """(2, 3) box around what the cameras look at: the sparse points inside the camera ring.

    Points within 0.75 × the median horizontal camera radius of the cameras' centroid, 2–98th
    percentile per axis, grown by ``margin``; the cameras' own box when fewer than 20 such points.
    """
    c0 = centres.mean(0)
    r = np.median(np.linalg.norm(centres[:, :2] - c0[:2], axis=1))
    inside = points[np.linalg.norm(points[:, :2] - c0[:2], axis=1) < 0.75 * r] if len(points) else points
    if len(inside) >= 20:
        lo, hi = np.percentile(inside, 2, axis=0), np.percentile(inside, 98, axis=0)
    else:
        lo, hi = centres.min(0), centres.max(0)
    return np.stack([lo - margin, hi + margin])
