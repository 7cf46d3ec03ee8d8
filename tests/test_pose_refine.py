"""Frozen-field test-view refinement against ground truth: an analytic, near-opaque coloured sphere field
(no training), views rendered exactly by ray–sphere intersection, start poses perturbed by known errors."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sapling_jax.coupling.evaluate import rotation_angle_deg
from sapling_jax.geometry import se3_exp
from sapling_jax.io import CameraModel
from sapling_jax.nerf.occupancy import init_grid
from sapling_jax.nerf.pose_refine import refine_poses
from sapling_jax.nerf.rays import pixel_directions
from sapling_jax.nerf.renderer import RenderSpec

sphere = pytest.importorskip("tests.test_nerf_train", reason="the NeRF engineer's analytic sphere scene")

BOX = ((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5))


class SphereField:
    """``σ = 2000·sigmoid((r − |x|)/5 mm)``, colour ``½ + ½ x/r``: the analytic sphere of ``sphere_view``."""

    def apply(self, params, x01, dirs, image_idx, method=None):
        lo, hi = jnp.asarray(BOX[0]), jnp.asarray(BOX[1])
        x = lo + x01 * (hi - lo)
        n = jnp.linalg.norm(x, axis=-1)
        sigma = 2000.0 * jax.nn.sigmoid((sphere.RADIUS - n) / 0.005)
        rgb = jnp.clip(0.5 + 0.5 * x / sphere.RADIUS, 0.0, 1.0)
        return sigma, rgb


def test_refine_poses_recovers_perturbed_view_rotations():
    """Rotation errors of 3° shrink below 40 %; the camera centre of a sphere is only weakly observable (its
    silhouette is the same along a circle of positions, only the smooth colour tells them apart), so its
    error is only required not to grow by more than 1.5 cm."""
    cam = CameraModel(48, 48, 53.0, 53.0, 24.0, 24.0)
    T_true = np.stack([sphere.look_at(1.6 * np.array([np.cos(a), np.sin(a), 0.4])) for a in (0.3, 2.5)])
    rgb = [sphere.sphere_view(cam, T)[0].reshape(-1, 3) for T in T_true]
    xi = np.array([[0.05, 0.0, 0.0, 0.0, np.deg2rad(3.0), 0.0], [0.0, -0.04, 0.03, np.deg2rad(3.0), 0.0, 0.0]])
    T0 = T_true @ se3_exp(xi)
    spec = RenderSpec(BOX, BOX, 192, 2 * 384 * 192, "white")
    T, losses = refine_poses(SphereField(), {}, init_grid(16), spec, T0, [pixel_directions(cam)] * 2, rgb,
                             steps=100, lr=2e-3, lr_final=2e-4, n_rays=384, seed=0)

    def err(A):
        return (np.linalg.norm(A[:, :3, 3] - T_true[:, :3, 3], axis=1),
                rotation_angle_deg(np.swapaxes(A[:, :3, :3], 1, 2) @ T_true[:, :3, :3]))

    t0, r0 = err(T0)
    t1, r1 = err(T)
    assert np.all(r1 < 0.4 * r0), (r0, r1)
    assert np.all(t1 < t0 + 0.015), (t0, t1)
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:10])


def test_refine_poses_zero_steps_and_bad_input():
    T0 = np.tile(np.eye(4), (2, 1, 1))
    d = [np.zeros((4, 3))] * 2
    T, losses = refine_poses(SphereField(), {}, init_grid(8), RenderSpec(BOX, BOX, 16, 1024), T0, d, d, steps=0)
    assert np.array_equal(T, T0) and losses == []
    with pytest.raises(ValueError, match="2 poses but 1"):
        refine_poses(SphereField(), {}, init_grid(8), RenderSpec(BOX, BOX, 16, 1024), T0, d[:1], d[:1])
