"""The learnable Sim(3) ``S = T_M_F`` (SfM frame F → map frame M) as a zero-initialised perturbation.

Around an initial ``S0 = (s0, R0, t0)`` (the Umeyama result) the parameters ``θ = (log_s, phi, tau)``
give ``s = s0·e^{log_s}``, ``R = exp(phi^)·R0``, ``t = t0 + tau`` — log-scale (so ``s > 0`` always and
steps are relative), a left so(3) rotation increment and a translation. At ``θ = 0`` the map is ``S0``
exactly for any ``R0`` (rotations by π included: no log of ``R0`` is ever taken), and the gradient at
``θ = 0`` is the well-conditioned one of ``exp`` at the identity.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from sapling_jax.geometry.lie_jax import so3_exp


def sim3_split(S: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """``S = [[s R, t], [0, 1]] -> (s, R, t)`` with ``s = det(sR)^{1/3}`` (host, float64)."""
    S = np.asarray(S, np.float64)
    sR = S[:3, :3]
    det = np.linalg.det(sR)
    if not np.isfinite(det) or det <= 0:
        raise ValueError(f"not a similarity: det(sR) = {det}")
    s = float(np.cbrt(det))
    R = sR / s
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6:
        raise ValueError("not a similarity: the 3×3 block is not a scaled rotation")
    return s, R, S[:3, 3].copy()


def sim3_params_zero(dtype=jnp.float32) -> dict:
    """``θ = 0``: ``{"log_s": (), "phi": (3,), "tau": (3,)}``."""
    return {"log_s": jnp.zeros((), dtype), "phi": jnp.zeros(3, dtype), "tau": jnp.zeros(3, dtype)}


def sim3_apply_params(theta: dict, s0, R0, t0) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """``(s, R, t) = (s0 e^{log_s}, exp(phi^) R0, t0 + tau)``."""
    s = s0 * jnp.exp(theta["log_s"])
    R = so3_exp(theta["phi"]) @ R0
    return s, R, t0 + theta["tau"]


def sim3_params_matrix(theta: dict, s0, R0, t0) -> jnp.ndarray:
    """The 4×4 ``[[s R, t], [0, 1]]`` of :func:`sim3_apply_params`."""
    s, R, t = sim3_apply_params(theta, s0, R0, t0)
    top = jnp.concatenate([s * R, t[:, None]], axis=1)
    return jnp.concatenate([top, jnp.array([[0.0, 0.0, 0.0, 1.0]], top.dtype)], axis=0)
