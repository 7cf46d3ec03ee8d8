"""Test-view pose refinement with the field frozen (fair evaluation of pose-refined models, BARF/CamP).

The pose is ``T = T_0 · exp(ξ^)`` with a camera-frame twist ``ξ = (ρ, φ)`` (``lie_jax.se3_exp``),
optimised by Adam on the photometric loss of random pixels of the view; field and grid stay fixed.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sapling_jax.geometry.lie_jax import se3_exp

from .field import RadianceField
from .losses import photometric
from .occupancy import OccupancyGrid
from .rays import rays_from_poses
from .renderer import RenderSpec, render_rays


def refine_pose(model: RadianceField, params, grid: OccupancyGrid, spec: RenderSpec, d_cam: np.ndarray,
                rgb: np.ndarray, T0: np.ndarray, steps: int = 100, lr: float = 1e-3, n_rays: int = 1024,
                seed: int = 0) -> tuple[np.ndarray, list[float]]:
    """``(T_local_cam (4, 4), losses)`` refined from ``T0`` on the pixels ``d_cam (P, 3)``/``rgb (P, 3)``."""
    tx = optax.adam(lr)
    xi = jnp.zeros(6, jnp.float32)
    opt = tx.init(xi)
    T0j = jnp.asarray(T0, jnp.float32)
    d_all, c_all = jnp.asarray(d_cam), jnp.asarray(rgb)

    @partial(jax.jit, donate_argnums=(0, 1))
    def step(xi, opt, key):
        k_idx, k_march = jax.random.split(key)
        idx = jax.random.randint(k_idx, (n_rays,), 0, d_all.shape[0])

        def loss_fn(xi):
            T = T0j @ se3_exp(xi)
            o, d = rays_from_poses(jnp.broadcast_to(T[:3, :3], (n_rays, 3, 3)),
                                   jnp.broadcast_to(T[:3, 3], (n_rays, 3)), d_all[idx])
            out = render_rays(model, params, o, d, jnp.full(n_rays, -1, jnp.int32), grid, spec, key=k_march)
            return photometric(out["rgb"], c_all[idx], out["ray_complete"], "l2")

        loss, g = jax.value_and_grad(loss_fn)(xi)
        upd, opt = tx.update(g, opt, xi)
        return optax.apply_updates(xi, upd), opt, loss

    key = jax.random.PRNGKey(seed)
    losses = []
    for k in range(steps):
        xi, opt, loss = step(xi, opt, jax.random.fold_in(key, k))
        losses.append(float(loss))
    T = np.asarray(T0, np.float64) @ np.asarray(se3_exp(xi), np.float64)
    return T, losses
