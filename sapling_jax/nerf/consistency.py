"""Multi-view depth consistency of back-projected points (the fusion check of MVS, e.g. COLMAP's fuser).

Each training view ``j`` gives a depth map ``D_j`` (the rendered median depth, ``inf`` where ``A < ½``).
A point ``p`` projects into view ``j`` at pixel ``π_j(p)`` with ray distance ``d_j(p) = ‖p − o_j‖``; view
``j`` *confirms* ``p`` when some pixel ``q`` of the ``(2w+1)²`` neighbourhood of ``π_j(p)`` has

    |D_j(q) − d_j(p)| < τ + d_j(p)·s/f          (τ metric tolerance, s/f one pixel's angular size)

The support ``n(p)`` is the number of views other than the one ``p`` came from that confirm it. A
surface is seen at the same depth from many viewpoints; a floater explains the background of one or a
few views (a parallax the direction-only background cannot) and is not where the other views' rays
stop. The neighbourhood keeps branches narrower than a pixel, which a projection can miss by one pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sapling_jax.io.cameras import CameraModel, project


@dataclass
class DepthMap:
    """One view's rendered median depth ``depth (h, w)`` (``inf`` = no surface), accumulation and depth
    spread ``t_¾ − t_¼`` (None = not rendered), sampled every ``stride``-th pixel of ``camera``, at pose
    ``T_local_cam``."""

    camera: CameraModel
    T_local_cam: np.ndarray
    stride: int
    depth: np.ndarray
    acc: np.ndarray
    spread: np.ndarray | None = None


def depth_pixels(points: np.ndarray, view: DepthMap, tol: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where ``points (N, 3)`` fall in ``view``'s depth map: pixel indices ``iu, iv`` (N,) of the map (every
    ``stride``-th pixel; may lie outside it), whether each is in front of the camera, its ray distance
    ``d_j(p)`` and the tolerance ``τ + d_j(p)·s/f``."""
    uv, z = project(points, view.camera, view.T_local_cam)
    finite = np.isfinite(uv).all(axis=1)
    iu = np.floor(np.where(finite, uv[:, 0], -1.0) / view.stride).astype(np.int64)
    iv = np.floor(np.where(finite, uv[:, 1], -1.0) / view.stride).astype(np.int64)
    d = np.linalg.norm(points - view.T_local_cam[:3, 3], axis=1)
    return iu, iv, z > 1e-6, d, tol + d * view.stride / view.camera.fx


def confirmations(points: np.ndarray, view: DepthMap, tol: float, window: int = 1) -> np.ndarray:
    """Whether ``view`` confirms each of ``points (N, 3)`` (see the module docstring), (N,) bool."""
    iu, iv, front, d, bound = depth_pixels(points, view, tol)
    h, w = view.depth.shape
    ok = np.zeros(len(points), bool)
    for dv in range(-window, window + 1):
        for du in range(-window, window + 1):
            u, v = iu + du, iv + dv
            inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
            D = np.full(len(points), np.inf)
            D[inside] = view.depth[v[inside], u[inside]]
            ok |= np.abs(D - d) < bound
    return ok


def support(points: np.ndarray, source: np.ndarray, views: list[DepthMap], tol: float, window: int = 1
            ) -> np.ndarray:
    """``n(p)`` for ``points (N, 3)`` back-projected from views ``source (N,)``: confirming views ``j ≠ source``."""
    n = np.zeros(len(points), np.int64)
    for j, view in enumerate(views):
        n += confirmations(points, view, tol, window) & (source != j)
    return n
