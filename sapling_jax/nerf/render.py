"""Volume rendering (Max 1995; NeRF quadrature) along the samples of each ray.

With optical thickness ``τ_i = σ_i δ_i``, opacity ``α_i = 1 − exp(−τ_i)``, transmittance
``T_i = exp(−Σ_{j<i} τ_j)`` and weights ``w_i = T_i α_i``: colour ``C = Σ w_i c_i + (1 − A) c_bg``,
accumulation ``A = Σ w_i = 1 − exp(−Σ τ_i) ≤ 1`` and depth ``D = Σ w_i t_i / A``.
"""

from __future__ import annotations

import jax.numpy as jnp


def render_weights(sigma: jnp.ndarray, deltas: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Weights ``w (R, S)`` and transmittance ``T (R, S)`` from densities and step lengths ``(R, S)``."""
    tau = sigma * deltas
    excl = jnp.cumsum(tau, axis=-1) - tau
    trans = jnp.exp(-excl)
    return trans * (1.0 - jnp.exp(-tau)), trans


def composite(weights: jnp.ndarray, rgb: jnp.ndarray, t: jnp.ndarray, background: jnp.ndarray
              ) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """``(C (R, 3), D (R,), A (R,))`` for weights ``(R, S)``, colours ``(R, S, 3)``, sample depths ``(R, S)``."""
    acc = jnp.sum(weights, axis=-1)
    color = jnp.sum(weights[..., None] * rgb, axis=-2) + (1.0 - acc)[..., None] * background
    depth = jnp.sum(weights * t, axis=-1) / jnp.maximum(acc, 1e-6)
    return color, depth, acc
