"""The device's three cameras and the renderer (RGB, depth, part labels) by ray casting.

Pixel rays follow the OpenCV model with the COLMAP / nerfstudio pixel convention (the centre of pixel
``(i, j)`` is at ``(u, v) = (i + 0.5, j + 0.5)``): a pixel is
undistorted (:func:`sapling_jax.io.cameras.pixel_rays`, the one the NeRF casts its rays with) and the
ray is ``(x, y, 1)`` in the camera frame (x right, y down, z forward). Shading: sun (Lambert, cast
shadows by a shadow ray, light through leaves from behind) + sky ambient, procedural albedo texture,
an exposure gain, optional motion blur (sub-frame poses averaged), sensor noise, sRGB-like gamma.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sapling_jax.io import CameraModel, RigCalibration
from sapling_jax.io.cameras import pixel_rays

from .mesh import GROUND, LEAF, OTHER, WOOD
from .scene import Scene
from .texture import fbm, value_noise

SKY = 255  # label of pixels that hit nothing


def make_rig(width: int, height: int, hfov_deg: float = 90.0) -> RigCalibration:
    """Front, left and right cameras (``cam0..2``) on the base frame (x forward, y left, z up).

    Mild OPENCV distortion (k1 k2 p1 p2), pinhole focal from the horizontal field of view.
    """
    fx = 0.5 * width / np.tan(np.deg2rad(hfov_deg) / 2)
    cam = CameraModel(
        width,
        height,
        fx,
        fx,
        (width - 1) / 2 + 0.3,
        (height - 1) / 2 - 0.2,
        "OPENCV",
        np.array([-0.06, 0.012, 4e-4, -3e-4]),
    )
    # columns: camera x (right), y (down), z (forward) in base coordinates
    R_front = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], np.float64)
    R_left = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], np.float64)
    R_right = np.array([[-1, 0, 0], [0, 0, -1], [0, -1, 0]], np.float64)
    T = {}
    for name, R, t in (
        ("cam0", R_front, [0.12, 0.0, 0.06]),
        ("cam1", R_left, [0.06, 0.06, 0.06]),
        ("cam2", R_right, [0.06, -0.06, 0.06]),
    ):
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = R, t
        T[name] = M
    cams = {
        name: CameraModel(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, cam.model, cam.dist.copy())
        for name in T
    }
    return RigCalibration(cams, T, {"device": "synthetic handheld (3 cameras + Hesai QT64-like LiDAR)"})


@dataclass
class Light:
    """Unit direction to the sun (W), sun and sky radiance (RGB), background sky colours."""

    sun_dir: np.ndarray
    sun: np.ndarray
    ambient: np.ndarray
    sky_zenith: np.ndarray
    sky_horizon: np.ndarray


def make_light(elevation_deg: float, azimuth_deg: float, overcast: float = 0.0) -> Light:
    el, az = np.deg2rad(elevation_deg), np.deg2rad(azimuth_deg)
    d = np.array([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])
    sun = (1.0 - 0.7 * overcast) * np.array([1.15, 1.05, 0.92])
    ambient = (0.35 + 0.25 * overcast) * np.array([0.75, 0.85, 1.0])
    return Light(
        d,
        sun,
        ambient,
        np.array([0.35, 0.55, 0.88]) * (1 - 0.3 * overcast) + 0.3 * overcast,
        np.array([0.78, 0.84, 0.92]),
    )


_TEX = {WOOD: (25.0, 0.55), LEAF: (30.0, 0.35), GROUND: (2.5, 0.8), OTHER: (0.7, 1.4)}


def shade_albedo(scene: Scene, face: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Face albedo times a procedural texture of the surface point (bark, leaf, leaf-litter patterns)."""
    albedo = scene.mesh.albedo[face].astype(np.float64)
    labels = scene.mesh.labels[face]
    out = albedo.copy()
    for lab, (freq, amp) in _TEX.items():
        m = labels == lab
        if m.any():
            q = p[m] * freq
            if lab == WOOD:
                q = q * np.array([1.0, 1.0, 0.25])  # bark furrows run along the stem
            n = fbm(q, 2 if lab == LEAF else 3, seed=lab)
            if lab == GROUND:  # fine litter grain on top of the patches
                n = n + 0.5 * (value_noise(p[m] * freq * 6, seed=lab + 7) - 0.5)
            tint = 1.0 + amp * n
            if lab == GROUND:  # moss and leaf-litter patches
                moss = np.clip((value_noise(p[m] * 0.6, seed=11) - 0.5) * 4, -1, 1)[:, None]
                out[m] = albedo[m] * tint[:, None] * (1 + 0.35 * moss * np.array([-0.4, 0.5, -0.6]))
            else:
                out[m] = albedo[m] * tint[:, None]
    return np.clip(out, 0.0, 1.0)


@dataclass
class Render:
    rgb: np.ndarray  # (H, W, 3) float32 in [0, 1] (after exposure, noise, gamma)
    depth: np.ndarray  # (H, W) float32 z-depth along the optical axis (m), 0 on the sky
    label: np.ndarray  # (H, W) uint8 part label (0 wood, 1 leaf, 2 ground, 3 other, 255 sky)
    instance: np.ndarray  # (H, W) uint8 sapling index + 1, 0 elsewhere


def _radiance(scene: Scene, light: Light, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, object]:
    hits = scene.cast(o, d)
    h = hits.hit
    rad = np.empty(d.shape)
    sky_t = np.clip(d[..., 2], 0, 1)[..., None]
    rad[:] = light.sky_horizon * (1 - sky_t) + light.sky_zenith * sky_t
    if h.any():
        p = o + hits.t[h][:, None] * d[h] if o.ndim == 1 else o[h] + hits.t[h][:, None] * d[h]
        n = hits.normal[h]
        n = np.where((np.sum(n * d[h], -1) > 0)[:, None], -n, n)  # face the viewer (leaves are two-sided)
        face = hits.face[h]
        albedo = shade_albedo(scene, face, p)
        cos = n @ light.sun_dir
        lab = scene.mesh.labels[face]
        through = (lab == LEAF) & (cos < 0)
        direct = np.where(through, 0.35 * -cos, np.maximum(cos, 0))
        lit = direct > 0
        shadow_n = np.where(through[:, None], -n, n)
        blocked = np.zeros(len(p), bool)
        if lit.any():
            blocked[lit] = scene.occluded(
                p[lit] + 2e-3 * shadow_n[lit], np.broadcast_to(light.sun_dir, (lit.sum(), 3))
            )
        sun = np.where(blocked, 0.0, direct)[:, None] * light.sun
        sky = light.ambient * (0.55 + 0.45 * np.clip(n[:, 2], -1, 1))[:, None]
        rad[h] = albedo * (sun + sky)
    return rad, hits


def render(
    scene: Scene,
    cam: CameraModel,
    T_W_cam: np.ndarray | list[np.ndarray],
    light: Light,
    exposure: float,
    noise_sigma: float,
    rng: np.random.Generator,
    rays_c: np.ndarray | None = None,
) -> Render:
    """Render one image; a list of poses is a motion-blurred exposure (their radiance is averaged).

    ``rays_c`` are the camera's :func:`pixel_rays` when precomputed (they depend on the camera only).
    """
    poses = [T_W_cam] if isinstance(T_W_cam, np.ndarray) and T_W_cam.ndim == 2 else list(T_W_cam)
    rays_c = pixel_rays(cam) if rays_c is None else rays_c
    acc = np.zeros((cam.height, cam.width, 3))
    mid = poses[len(poses) // 2]
    hits_mid = None
    for T in poses:
        d = rays_c @ T[:3, :3].T
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        rad, hits = _radiance(scene, light, T[:3, 3], d)
        acc += rad
        if T is mid:
            hits_mid = hits
    lin = exposure * acc / len(poses)
    lin = lin + rng.normal(0.0, noise_sigma, lin.shape) * np.sqrt(np.clip(lin, 0, None) + 0.02)
    rgb = np.clip(lin, 0, 1) ** (1 / 2.2)
    zc = rays_c[..., 2] / np.linalg.norm(rays_c, axis=-1)  # cos of the angle to the optical axis
    depth = np.where(hits_mid.hit, hits_mid.t * zc, 0.0)
    face = hits_mid.face
    label = np.where(hits_mid.hit, scene.mesh.labels[np.maximum(face, 0)], SKY).astype(np.uint8)
    inst = np.where(hits_mid.hit, scene.mesh.instance[np.maximum(face, 0)], 0).astype(np.uint8)
    return Render(rgb.astype(np.float32), depth.astype(np.float32), label, inst)
