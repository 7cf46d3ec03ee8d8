"""The SLAM tie term and the prior on the per-frame corrections.

With the coupled camera pose ``P_k = N(S·z_k)·exp(δ_k)`` and the SLAM camera pose
``y_k = x_k T_base_cam``, the residual is ``r_k = log(P_k^{-1} y_k) ∈ se(3)`` (``(rho, phi)``,
translation first), whitened by the SLAM standard deviations ``σ_k`` (6,), so
``e_k² = ‖r_k‖²_Σ = Σ_i (r_ki/σ_ki)²``. The tie is ``mean_k ρ(e_k²)`` with a robust kernel ρ on the
squared Mahalanobis distance (scale ``c`` in σ units):

- ``l2``: ``ρ(e²) = e²``;
- ``huber``: ``e²`` for ``e ≤ c``, ``2 c e − c²`` above;
- ``cauchy``: ``c² log(1 + e²/c²)``.

The prior is ``mean_k ‖δ_k / σ_δ‖²``. Both are means over frames, so they weigh the same per frame as
the photometric term (a mean over rays drawn uniformly from the frames).
"""

from __future__ import annotations

import jax.numpy as jnp

from sapling_jax.geometry.lie_jax import se3_log

KERNELS = ("l2", "huber", "cauchy")


def robust_kernel(e2: jnp.ndarray, kind: str = "huber", c: float = 2.0) -> jnp.ndarray:
    """``ρ(e²)`` elementwise; all kernels agree with ``e²`` to first order at 0."""
    if kind == "l2":
        return e2
    if kind == "huber":
        # sqrt only where e > c, so the gradient at e2 = 0 stays finite
        big = e2 > c * c
        e = jnp.sqrt(jnp.where(big, e2, c * c))
        return jnp.where(big, 2 * c * e - c * c, e2)
    if kind == "cauchy":
        return c * c * jnp.log1p(e2 / (c * c))
    raise ValueError(f"robust kernel {kind!r}: expected one of {KERNELS}")


def tie_residuals(R: jnp.ndarray, t: jnp.ndarray, R_y: jnp.ndarray, t_y: jnp.ndarray) -> jnp.ndarray:
    """``r_k = log(P_k^{-1} y_k)`` (N, 6) for ``P_k = [R|t]`` and ``y_k = [R_y|t_y]`` (N, 3, 3)/(N, 3)."""
    Rt = jnp.swapaxes(R, -1, -2)
    dR = Rt @ R_y
    dt = jnp.einsum("nij,nj->ni", Rt, t_y - t)
    top = jnp.concatenate([dR, dt[..., None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], R.dtype), (R.shape[0], 1, 4))
    return se3_log(jnp.concatenate([top, bottom], axis=-2))


def _mean(x: jnp.ndarray, real: jnp.ndarray | None) -> jnp.ndarray:
    return jnp.mean(x) if real is None else jnp.sum(x * real) / jnp.sum(real)


def tie_loss(R, t, R_y, t_y, inv_sigma: jnp.ndarray, kind: str = "huber", c: float = 2.0,
             real: jnp.ndarray | None = None) -> jnp.ndarray:
    """``mean_k ρ(‖r_k‖²_Σ)`` with ``inv_sigma`` (N, 6) or (6,) the inverse SLAM standard deviations; ``real``
    (N,) 1/0: the mean over the frames with 1 only (padding rows, whose residual is set to 0)."""
    if real is not None:  # a padding row's pose is y itself: log(I) = 0, finite gradients whatever R, t are
        R = jnp.where(real[:, None, None] > 0, R, R_y)
        t = jnp.where(real[:, None] > 0, t, t_y)
    r = tie_residuals(R, t, R_y, t_y) * inv_sigma
    return _mean(robust_kernel(jnp.sum(r * r, axis=-1), kind, c), real)


def delta_prior(delta: jnp.ndarray, inv_sigma: jnp.ndarray, real: jnp.ndarray | None = None) -> jnp.ndarray:
    """``mean_k ‖δ_k / σ_δ‖²`` for corrections ``delta`` (N, 6) (the ``real`` rows only, as in :func:`tie_loss`)."""
    d = delta * inv_sigma
    return _mean(jnp.sum(d * d, axis=-1), real)
