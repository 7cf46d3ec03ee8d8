"""Test-view pose refinement with the field frozen (fair evaluation of pose-refined models, BARF/CamP).

View ``k``'s pose is ``T_k = T0_k · exp(ξ_k^)`` with a camera-frame twist ``ξ_k = (ρ, φ)``
(``lie_jax.se3_exp``); all views' twists are optimised together by Adam (learning rate ``lr`` decaying
exponentially to ``lr_final``) on the photometric L2 of ``n_rays`` random pixels *per view* per step.
The field, the occupancy grid and the mean appearance embedding stay fixed, so a view cannot change the
scene, only where it looks from. The one refiner of the codebase: ``sapling-jax eval refine_poses=true``
and the coupling ablation both call :func:`refine_poses`.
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


def refine_poses(model: RadianceField, params, grid: OccupancyGrid, spec: RenderSpec, T0: np.ndarray,
                 d_cam: list[np.ndarray], rgb: list[np.ndarray], steps: int = 100, lr: float = 1e-3,
                 lr_final: float | None = None, n_rays: int = 1024, seed: int = 0
                 ) -> tuple[np.ndarray, list[float]]:
    """Refined ``T_local_cam (M, 4, 4)`` from ``T0 (M, 4, 4)`` and the loss per step.

    ``d_cam[k] (P_k, 3)`` / ``rgb[k] (P_k, 3)``: camera-frame directions and colours of view ``k``'s
    pixels (views may differ in size); ``lr_final`` None = constant ``lr``; ``steps = 0`` returns ``T0``."""
    T0 = np.asarray(T0, np.float64).reshape(-1, 4, 4)
    m = len(T0)
    if len(d_cam) != m or len(rgb) != m:
        raise ValueError(f"{m} poses but {len(d_cam)} direction sets and {len(rgb)} colour sets")
    if steps <= 0:
        return T0.copy(), []
    sizes = np.array([len(d) for d in d_cam], np.int64)
    starts = jnp.asarray(np.concatenate([[0], np.cumsum(sizes)[:-1]]), jnp.int32)
    sizes_j = jnp.asarray(sizes, jnp.float32)
    d_all = jnp.asarray(np.concatenate(d_cam).astype(np.float32))
    c_all = jnp.asarray(np.concatenate(rgb).astype(np.float32))
    R0 = jnp.asarray(T0[:, :3, :3], jnp.float32)
    t0 = jnp.asarray(T0[:, :3, 3], jnp.float32)
    view = jnp.repeat(jnp.arange(m, dtype=jnp.int32), n_rays)
    tx = optax.adam(lr if lr_final is None else optax.exponential_decay(lr, steps, lr_final / lr))

    def loss_fn(xi, key, params, grid):
        k_idx, k_march = jax.random.split(key)
        # stratified by view: n_rays uniform pixels of every view
        idx = starts[view] + (jax.random.uniform(k_idx, view.shape) * sizes_j[view]).astype(jnp.int32)
        idx = jnp.minimum(idx, starts[view] + sizes_j[view].astype(jnp.int32) - 1)
        D = se3_exp(xi)[view]
        R = R0[view] @ D[:, :3, :3]
        t = jnp.einsum("bij,bj->bi", R0[view], D[:, :3, 3]) + t0[view]
        o, d = rays_from_poses(R, t, d_all[idx])
        out = render_rays(model, params, o, d, jnp.full(view.shape, -1, jnp.int32), grid, spec, key=k_march)
        return photometric(out["rgb"], c_all[idx], out["ray_complete"], "l2")

    @partial(jax.jit, donate_argnums=(0, 1))
    def step(xi, opt, key, params, grid):  # field and grid as arguments: restored runs hold numpy leaves
        loss, g = jax.value_and_grad(loss_fn)(xi, key, params, grid)
        upd, opt = tx.update(g, opt, xi)
        return optax.apply_updates(xi, upd), opt, loss

    xi = jnp.zeros((m, 6), jnp.float32)
    opt = tx.init(xi)
    key = jax.random.PRNGKey(seed)
    losses = []
    for k in range(steps):
        xi, opt, loss = step(xi, opt, jax.random.fold_in(key, k), params, grid)
        losses.append(float(loss))
    return T0 @ np.asarray(se3_exp(jnp.asarray(xi)), np.float64), losses
