"""Frames → training arrays: checked poses, downscaled images, held-out split, per-pixel rays, scene boxes.

Images come through ``sapling_jax.io.read_image`` (RGBA composited on white when ``white_background``)
and are area-downscaled by an integer ``downscale`` with the camera scaled to match (pixel centres stay
consistent: ``u' + ½ = (u + ½)/f``). Every ``holdout_every``-th frame (``i % k == 0``, the LLFF
convention) is held out for evaluation. Poses stay in the re-centred local frame of :class:`Frames`;
the NeRF box is ``frames.aabb`` (the sapling) or, without one, a cube around the point nearest to
all optical axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sapling_jax.io.cameras import CameraModel, distort
from sapling_jax.io.errors import InputError
from sapling_jax.io.frames import Frames

from .rays import pixel_directions


@dataclass
class RayData:
    """All pixels of a set of frames: ``d_cam (P, 3)`` camera-frame directions, ``rgb (P, 3)``,
    ``cam_idx (P,)`` index of the frame; ``shapes`` (H, W) per frame."""

    d_cam: np.ndarray
    rgb: np.ndarray
    cam_idx: np.ndarray
    shapes: list[tuple[int, int]]
    depth: np.ndarray | None = None


def check_frames(frames: Frames, source: str | None = None, tol: float = 1e-3) -> None:
    """Raise :class:`InputError` on no frames, NaN poses, non-orthonormal rotations or an empty box."""
    where = source or (str(frames.image_paths[0].parent) if len(frames) else None)
    if len(frames) == 0:
        raise InputError(where, "no frames")
    T = frames.T_frame_cam
    bad = np.flatnonzero(~np.isfinite(T).all(axis=(1, 2)))
    if len(bad):
        raise InputError(where, f"pose of frame {bad[0]} ({frames.image_paths[bad[0]].name}) is not finite")
    R = T[:, :3, :3]
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = np.flatnonzero((err > tol) | (det < 0))
    if len(bad):
        i = bad[0]
        raise InputError(where, f"rotation of frame {i} ({frames.image_paths[i].name}) is not orthonormal "
                                f"(|RᵀR − I| = {err[i]:.2e}, det = {det[i]:.3f})")
    if frames.aabb is not None:
        a = frames.aabb
        if not np.isfinite(a).all() or np.any(a[1] <= a[0]):
            raise InputError(where, f"empty or invalid aabb {a.tolist()} (need min < max on every axis)")


def holdout_split(n: int, holdout_every: int) -> tuple[np.ndarray, np.ndarray]:
    """``(train, test)`` indices: every ``holdout_every``-th frame is a test view (none when ≤ 0)."""
    idx = np.arange(n)
    if holdout_every <= 0 or n < 2:
        return idx, idx[:0]
    test = idx % holdout_every == 0
    return idx[~test], idx[test]


def downscale_camera(camera: CameraModel, factor: int) -> CameraModel:
    """The camera of an image area-downscaled by the integer ``factor`` (cropped to a multiple of it)."""
    f = float(factor)
    return CameraModel(camera.width // factor, camera.height // factor, camera.fx / f, camera.fy / f,
                       camera.cx / f, camera.cy / f, camera.model, camera.dist.copy())


def downscale_image(img: np.ndarray, factor: int) -> np.ndarray:
    """Block mean over ``factor × factor`` pixels."""
    if factor == 1:
        return img
    h, w = img.shape[0] // factor, img.shape[1] // factor
    return img[:h * factor, :w * factor].reshape(h, factor, w, factor, -1).mean(axis=(1, 3))


def load_images(frames: Frames, downscale: int = 1, white_background: bool = False) -> list[np.ndarray]:
    """Float32 ``(H, W, 3)`` images of the frames at ``1/downscale``; InputError for missing/mis-sized ones."""
    from sapling_jax.io import read_image

    images = []
    for path, cam in zip(frames.image_paths, frames.cameras, strict=True):
        if not path.exists():
            raise InputError(path, "image listed in the frames is missing")
        img = np.asarray(read_image(path, white_background=white_background), np.float32)[..., :3]
        if img.shape[:2] != (cam.height, cam.width):
            raise InputError(path, f"image is {img.shape[1]}×{img.shape[0]}, camera says {cam.width}×{cam.height}")
        images.append(downscale_image(img, downscale))
    return images


def scaled_frames(frames: Frames, downscale: int) -> Frames:
    """The frames with cameras for images downscaled by ``downscale``."""
    out = frames.subset(np.arange(len(frames)))
    out.cameras = [downscale_camera(c, downscale) for c in frames.cameras]
    return out


def lidar_depth_map(points: np.ndarray, camera: CameraModel, T_local_cam: np.ndarray) -> np.ndarray:
    """``(H, W)`` ray depths (along the unit ray, 0 = no return) of LiDAR points (local frame) seen by a camera.

    Points ``p_c = Rᵀ(p − t)`` with ``z > 0`` project through the camera's distortion to a pixel; the
    nearest return per pixel wins (z-buffer); depth along the unit ray is ``z·‖(x/z, y/z, 1)‖``."""
    pc = (np.asarray(points, np.float64) - T_local_cam[:3, 3]) @ T_local_cam[:3, :3]
    pc = pc[pc[:, 2] > 1e-6]
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    xd, yd = (x, y) if camera.model == "PINHOLE" or not np.any(camera.dist) else distort(x, y, camera.model,
                                                                                          camera.dist)
    u = np.floor(camera.fx * xd + camera.cx).astype(np.int64)
    v = np.floor(camera.fy * yd + camera.cy).astype(np.int64)
    ok = (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    depth = np.full(camera.height * camera.width, np.inf)
    np.minimum.at(depth, v[ok] * camera.width + u[ok], (pc[ok, 2] * np.sqrt(x[ok] ** 2 + y[ok] ** 2 + 1)))
    depth[~np.isfinite(depth)] = 0.0
    return depth.reshape(camera.height, camera.width).astype(np.float32)


def build_rays(frames: Frames, images: list[np.ndarray], depths: list[np.ndarray] | None = None) -> RayData:
    """Per-pixel camera-frame directions and colours of all frames (cameras must match the images),
    with optional per-pixel LiDAR ray depths (``depths[i] (H, W)``, 0 = none)."""
    dirs, rgbs, idx, shapes = [], [], [], []
    cache: dict[int, np.ndarray] = {}
    for i, (cam, img) in enumerate(zip(frames.cameras, images, strict=True)):
        if img.shape[:2] != (cam.height, cam.width):
            raise ValueError(f"frame {i}: image {img.shape[:2]} vs camera {(cam.height, cam.width)}")
        key = id(cam)
        if key not in cache:
            cache[key] = pixel_directions(cam)
        dirs.append(cache[key])
        rgbs.append(img.reshape(-1, 3).astype(np.float32))
        idx.append(np.full(cam.height * cam.width, i, np.int32))
        shapes.append((cam.height, cam.width))
    depth = None if depths is None else np.concatenate([np.asarray(d, np.float32).reshape(-1) for d in depths])
    return RayData(np.concatenate(dirs), np.concatenate(rgbs), np.concatenate(idx), shapes, depth)


def frustum_box(frames: Frames, bounds: np.ndarray) -> np.ndarray:
    """Box of all cameras' view frusta between their ``bounds (N, 2)`` near/far depths (LLFF scenes)."""
    pts = []
    for cam, T, (near, far) in zip(frames.cameras, frames.T_frame_cam, np.asarray(bounds), strict=True):
        u = np.array([0.0, cam.width, 0.0, cam.width])
        v = np.array([0.0, 0.0, cam.height, cam.height])
        d = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(4)], -1)
        for z in (0.9 * near, far):
            pts.append((d * z) @ T[:3, :3].T + T[:3, 3])
    pts = np.concatenate(pts)
    return np.stack([pts.min(0), pts.max(0)])


def scene_box(frames: Frames, box_scale: float = 0.5) -> np.ndarray:
    """``frames.aabb``; else the frusta box when the frames carry per-image depth ``bounds`` (LLFF); else
    a cube centred on the least-squares point nearest all optical axes, with half side ``box_scale ×``
    the median camera distance to it (object-centric captures)."""
    if frames.aabb is not None:
        return frames.aabb.copy()
    if "bounds" in frames.meta and len(frames.meta["bounds"]) == len(frames):
        return frustum_box(frames, frames.meta["bounds"])
    c = frames.T_frame_cam[:, :3, 3]
    z = frames.T_frame_cam[:, :3, 2]
    P = np.eye(3)[None] - z[:, :, None] * z[:, None, :]
    A = P.sum(0) + 1e-3 * len(c) * np.eye(3)
    centre = np.linalg.solve(A, np.einsum("nij,nj->i", P, c) + 1e-3 * len(c) * c.mean(0))
    half = box_scale * np.median(np.linalg.norm(c - centre, axis=1))
    return np.stack([centre - half, centre + half])


def grid_cube(aabb: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """The cube around ``aabb`` (side = its largest extent × (1 + margin)): the hash/occupancy grid box."""
    centre = aabb.mean(0)
    half = 0.5 * (aabb[1] - aabb[0]).max() * (1.0 + margin)
    return np.stack([centre - half, centre + half])
