"""Volume rendering (Max 1995; NeRF quadrature) along the samples of each ray.

With optical thickness ``τ_i = σ_i δ_i``, opacity ``α_i = 1 − exp(−τ_i)``, transmittance
``T_i = exp(−Σ_{j<i} τ_j)`` and weights ``w_i = T_i α_i``: colour ``C = Σ w_i c_i + (1 − A) c_bg``,
accumulation ``A = Σ w_i = 1 − exp(−Σ τ_i) ≤ 1`` and depth ``D = Σ w_i t_i / A``.

The ``packed_*`` forms work on the marcher's compacted sample buffer (samples sorted by ray, padding
last) so the cost follows the sample budget ``B``, not rays × candidate steps ``R·S``.
"""

from __future__ import annotations

import jax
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


def segment_starts(ray: jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
    """``first (B,)``: True at the first real sample of each ray in a ray-sorted packed buffer."""
    prev = jnp.concatenate([jnp.full((1,), -1, ray.dtype), ray[:-1]])
    return mask & (ray != prev)


def segmented_exclusive_cumsum(x: jnp.ndarray, first: jnp.ndarray) -> jnp.ndarray:
    """``Σ_{j<i, same ray} x_j`` over a packed buffer whose segments begin where ``first`` is True.

    A segmented scan (``(f, v) ∘ (g, w) = (f ∨ g, w if g else v + w)``): sums never cross a ray, so
    there is no cancellation against other rays' optical thickness as with one global cumsum."""

    def combine(a, b):
        fa, va = a
        fb, vb = b
        return fa | fb, jnp.where(fb, vb, va + vb)

    _, incl = jax.lax.associative_scan(combine, (first, x))
    return incl - x


def packed_weights(tau: jnp.ndarray, first: jnp.ndarray) -> jnp.ndarray:
    """``w_i = T_i α_i`` of packed samples with optical thickness ``tau (B,)`` (0 on padding)."""
    return jnp.exp(-segmented_exclusive_cumsum(tau, first)) * (1.0 - jnp.exp(-tau))


def packed_composite(weights: jnp.ndarray, rgb: jnp.ndarray, t: jnp.ndarray, segment: jnp.ndarray, n_rays: int,
                     background: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """:func:`composite` for packed samples: ``segment (B,)`` is each sample's ray (``n_rays`` = padding)."""

    def per_ray(v):
        return jax.ops.segment_sum(v, segment, n_rays + 1, indices_are_sorted=True)[:n_rays]

    acc = per_ray(weights)
    color = per_ray(weights[:, None] * rgb) + (1.0 - acc)[:, None] * background
    depth = per_ray(weights * t) / jnp.maximum(acc, 1e-6)
    return color, depth, acc


def packed_median_depth(weights: jnp.ndarray, tau: jnp.ndarray, t: jnp.ndarray, first: jnp.ndarray,
                        segment: jnp.ndarray, n_rays: int, delta: float) -> jnp.ndarray:
    """Median depth ``t*`` of each ray, where the accumulated opacity reaches ½ (``inf`` when ``A < ½``).

    Unlike the mean ``D`` it does not average a surface with what lies behind it, so back-projected
    points stay on the first surface a ray becomes opaque at. :func:`packed_quantile_depth` with ``q = ½``."""
    return packed_quantile_depth(weights, tau, t, first, segment, n_rays, delta, 0.5)


def packed_quantile_depth(weights: jnp.ndarray, tau: jnp.ndarray, t: jnp.ndarray, first: jnp.ndarray,
                          segment: jnp.ndarray, n_rays: int, delta: float, q: float | jnp.ndarray) -> jnp.ndarray:
    """Depth ``t_q`` of each ray where the accumulated opacity reaches ``q`` (``inf`` when ``A < q``); ``q`` is a
    number or one value per packed sample (a per-ray level, see :func:`packed_normalised_median_depth`).

    In the crossing sample (density ``σ = τ/δ`` constant over ``[t_i − δ/2, t_i + δ/2]``, entering
    transmittance ``T_i = 1 − Σ_{j<i} w_j``) ``T_i (1 − e^{−σ s}) = q − Σ_{j<i} w_j`` gives
    ``t_q = t_i − δ/2 + ln(T_i / (1 − q)) / σ``, so it is not quantised to the step."""
    before = segmented_exclusive_cumsum(weights, first)
    trans = jnp.maximum(1.0 - before, 1e-12)
    s = jnp.clip(delta * jnp.log(jnp.maximum(trans / (1.0 - q), 1.0)) / jnp.maximum(tau, 1e-12), 0.0, delta)
    t_hit = jnp.where(before + weights >= q, t - 0.5 * delta + s, jnp.inf)
    return jax.ops.segment_min(t_hit, segment, n_rays + 1, indices_are_sorted=True)[:n_rays]


def packed_normalised_median_depth(weights: jnp.ndarray, tau: jnp.ndarray, t: jnp.ndarray, first: jnp.ndarray,
                                   segment: jnp.ndarray, n_rays: int, delta: float, acc: jnp.ndarray) -> jnp.ndarray:
    """Depth where the accumulated opacity reaches ``A/2`` (the median of the ray's normalised weights ``w/A``),
    ``inf`` when ``A = 0``; equal to the median depth for an opaque ray.

    A branch thinner than a pixel covers only part of it, so its ray never becomes half opaque (``A < ½``) and
    has no median depth; its normalised median still lies on the branch."""
    q = 0.5 * jnp.concatenate([acc, jnp.zeros((1,), acc.dtype)])[segment]
    d = packed_quantile_depth(weights, tau, t, first, segment, n_rays, delta, q)
    return jnp.where(acc > 0, d, jnp.inf)


def packed_normalised_distance(t: jnp.ndarray, t_near: jnp.ndarray, t_far: jnp.ndarray, segment: jnp.ndarray,
                               delta: float | jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Normalised ray distance of packed samples (Mip-NeRF 360 with the identity as ``g``, a bounded scene):
    ``s_i = (t_i − t_n) / ℓ`` and interval ``Δs_i = δ / ℓ`` with ``ℓ = max(t_f − t_n, δ)`` of the sample's ray
    (``t_near``/``t_far (R,)``: its interval through the marching box; on padding, ``segment = R``, ``ℓ = δ``).

    ``ℓ ≥ δ`` because a ray that grazes the box (a chord shorter than one step) still gets a sample of length
    ``δ``: its ``Δs`` would exceed the whole ray and its intra-interval term ``⅓ w² Δs`` dominate the batch.
    ``t_n, t_f`` are constants of the normalisation (Mip-NeRF 360's near and far planes): no gradient flows through
    the box intersection, so the loss cannot move learnable poses to lengthen a ray's chord (a shift of all ``t_i``
    leaves ``L_dist`` unchanged, so as in scene units it does not move them at all)."""
    pad = jnp.zeros((1,), t_near.dtype)
    t_near, t_far = jax.lax.stop_gradient(t_near), jax.lax.stop_gradient(t_far)
    near = jnp.concatenate([t_near, pad])[segment]
    length = jnp.maximum(jnp.concatenate([t_far, pad])[segment] - near, delta)
    return (t - near) / length, delta / length
