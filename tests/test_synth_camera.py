"""Renderer on an analytic scene: a wall at a known distance gives exact z-depth; blur averages sub-poses."""

from __future__ import annotations

import numpy as np

from sapling_jax.io import CameraModel
from sapling_jax.io.cameras import distort, pixel_rays
from sapling_jax.synth.camera import make_light, render
from sapling_jax.synth.mesh import GROUND, TriMesh
from sapling_jax.synth.scene import Scene


def _wall(z: float) -> Scene:
    v = np.array([[-50, -50, z], [50, -50, z], [50, 50, z], [-50, 50, z]], np.float64)
    return Scene(TriMesh(v, [[0, 1, 2], [0, 2, 3]], GROUND, 0, [0.5, 0.5, 0.5]))


CAM = CameraModel(48, 36, 30.0, 31.0, 24.3, 17.8, "OPENCV", np.array([-0.08, 0.02, 1e-3, -5e-4]))


def test_pixel_rays_invert_the_distortion():
    uv = np.stack(np.meshgrid(np.arange(CAM.width) + 0.5, np.arange(CAM.height) + 0.5), -1)
    x = pixel_rays(CAM)[..., :2]
    back = np.stack(distort(x[..., 0], x[..., 1], CAM.model, CAM.dist), -1) * [CAM.fx, CAM.fy] + [CAM.cx, CAM.cy]
    assert np.abs(back - uv).max() < 1e-6


def test_wall_depth_is_exact_and_blur_averages():
    scene = _wall(3.0)  # camera at the origin looking along +z (OpenCV): the wall is at z-depth 3 m
    light = make_light(45, 0)
    r = render(scene, CAM, np.eye(4), light, 1.0, 0.0, np.random.default_rng(0))
    assert np.allclose(r.depth, 3.0, atol=1e-5) and np.all(r.label == GROUND)
    shifted = [np.eye(4) for _ in range(3)]
    for k, T in enumerate(shifted):
        T[0, 3] = 0.02 * (k - 1)
    blurred = render(scene, CAM, shifted, light, 1.0, 0.0, np.random.default_rng(0))
    lin = [render(scene, CAM, T, light, 1.0, 0.0, np.random.default_rng(0)).rgb.astype(np.float64) ** 2.2
           for T in shifted]
    assert np.allclose(blurred.rgb.astype(np.float64) ** 2.2, np.mean(lin, axis=0), atol=2e-5)
    assert np.allclose(blurred.depth, 3.0, atol=1e-5)
