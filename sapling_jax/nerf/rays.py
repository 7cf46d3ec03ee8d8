"""Camera rays: per-pixel camera-frame directions (undistorted, host side) and rays in the local frame.

For an OpenCV camera the pixel centre ``(u + ½, v + ½)`` is undistorted to normalised coordinates ``(x, y)``
(:func:`sapling_jax.io.cameras.pixel_rays`, shared with the synthetic renderer) and gives the camera-frame
direction ``d_c = (x, y, 1)``. A pose ``T_local_cam = [R | t]`` turns it into the ray ``o = t``,
``d = R d_c / ‖R d_c‖`` (done on the device, inside the jitted step, so gradients reach learnable poses).
``ray_box`` is the slab test giving near/far inside the box.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from sapling_jax.io.cameras import CameraModel, pixel_rays


def pixel_directions(camera: CameraModel) -> np.ndarray:
    """``(H·W, 3)`` float32 camera-frame directions ``(x, y, 1)`` of the pixel centres, row-major."""
    return pixel_rays(camera).reshape(-1, 3).astype(np.float32)


def rays_from_poses(R: jnp.ndarray, t: jnp.ndarray, d_cam: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Origins ``t`` and unit directions ``R d_c`` for poses ``R (B, 3, 3)``, ``t (B, 3)``, ``d_cam (B, 3)``."""
    d = jnp.einsum("bij,bj->bi", R, d_cam)
    return t, d / jnp.linalg.norm(d, axis=-1, keepdims=True)


def ray_box(origins: jnp.ndarray, dirs: jnp.ndarray, aabb: jnp.ndarray, near_min: float = 0.0
            ) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Slab test: ``near, far`` (B,) of the rays inside ``aabb = [min, max]``; ``near ≥ far`` when missed."""
    inv = 1.0 / jnp.where(jnp.abs(dirs) < 1e-9, jnp.where(dirs >= 0, 1e-9, -1e-9), dirs)
    t0 = (aabb[0] - origins) * inv
    t1 = (aabb[1] - origins) * inv
    near = jnp.maximum(jnp.max(jnp.minimum(t0, t1), axis=-1), near_min)
    far = jnp.min(jnp.maximum(t0, t1), axis=-1)
    return near, far
