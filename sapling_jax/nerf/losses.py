"""Training losses over a ray batch (means over the rays selected by ``mask``).

- photometric: Huber ``ρ_δ(r) = ½r²`` for ``|r| ≤ δ`` else ``δ(|r| − ½δ)`` (instant-ngp) or L2;
- distortion (Mip-NeRF 360, Barron et al. 2022): ``L_dist = Σ_ij w_i w_j |s_i − s_j| + ⅓ Σ_i w_i² Δs_i``
  in the O(S) form ``2 Σ_i w_i (s_i W_{<i} − (ws)_{<i}) + ⅓ Σ_i w_i² Δs_i`` (``W_{<i} = Σ_{j<i} w_j``,
  ``(ws)_{<i} = Σ_{j<i} w_j s_j``),
  on the normalised ray distance ``s = (g(t) − g(t_n)) / (g(t_f) − g(t_n))`` with ``g`` the identity (a bounded
  scene, no contraction) and ``[t_n, t_f]`` the ray's own interval through the marching box: ``s_i = (t_i − t_n)/ℓ``,
  ``Δs_i = δ/ℓ``, ``ℓ = max(t_f − t_n, δ)`` (:func:`~.render.packed_normalised_distance`). ``L_dist`` is then a number
  in ``[0, 1]`` per ray whatever the scene's unit: scaling the scene by ``c`` scales ``t``, ``t_n``, ``t_f`` and ``δ``
  by ``c`` and leaves ``s`` and ``Δs`` (and the weights, ``σ`` scaling by ``1/c``) unchanged, so one weight
  serves a sapling box in metres and a COLMAP scene in arbitrary units. With ``s = t``, ``Δs = δ`` (``metric``, the
  loss in scene units, ``c`` times larger in a ``c`` times larger scene) it is the form earlier presets were tuned
  in; kept for reproducing those figures and for a user who wants the fog penalty to follow metres, not the box;
- opacity: binary entropy of the accumulation ``−A log A − (1−A) log(1−A)`` (pushes rays to hit or miss);
- depth: ``|D − D_lidar|`` where a LiDAR depth is given (``> 0``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .render import segmented_exclusive_cumsum


def masked_mean(x: jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
    m = mask.astype(x.dtype).reshape(mask.shape + (1,) * (x.ndim - mask.ndim))
    return jnp.sum(x * m) / jnp.maximum(jnp.sum(m) * (x.size // mask.size), 1.0)


def photometric(pred: jnp.ndarray, target: jnp.ndarray, mask: jnp.ndarray, kind: str = "huber",
                delta: float = 0.1) -> jnp.ndarray:
    r = pred - target
    if kind == "l2":
        return masked_mean(r * r, mask)
    a = jnp.abs(r)
    return masked_mean(jnp.where(a <= delta, 0.5 * r * r, delta * (a - 0.5 * delta)), mask)


def distortion(weights: jnp.ndarray, s: jnp.ndarray, ds: float | jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
    """Mip-NeRF 360 distortion of ``weights (R, S)`` at sorted sample midpoints ``s (R, S)`` with interval lengths
    ``ds`` (a number or broadcastable to ``(R, S)``); ``s`` in whatever space the caller normalised it to."""
    w_before = jnp.cumsum(weights, axis=-1) - weights
    ws_before = jnp.cumsum(weights * s, axis=-1) - weights * s
    inter = 2.0 * jnp.sum(weights * (s * w_before - ws_before), axis=-1)
    intra = jnp.sum(weights**2 * ds, axis=-1) / 3.0
    return masked_mean(inter + intra, mask)


def opacity_entropy(acc: jnp.ndarray, mask: jnp.ndarray, eps: float = 1e-5) -> jnp.ndarray:
    a = jnp.clip(acc, eps, 1.0 - eps)
    return masked_mean(-(a * jnp.log(a) + (1.0 - a) * jnp.log(1.0 - a)), mask)


def depth_l1(depth: jnp.ndarray, target: jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
    return masked_mean(jnp.abs(depth - target), mask & (target > 0))


def packed_distortion(weights: jnp.ndarray, s: jnp.ndarray, first: jnp.ndarray, segment: jnp.ndarray,
                      ds: float | jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
    """:func:`distortion` on the renderer's packed samples (``segment`` = ray, ``R`` on padding): distances
    ``s (B,)`` and interval lengths ``ds`` (a number or ``(B,)``), e.g. the normalised ``s, Δs`` of
    :func:`~.render.packed_normalised_distance`, or ``t, δ`` for the loss in scene units. Padding samples
    (segment ``R``) are dropped whatever their values; the mean is over the rays of ``mask``."""
    n_rays = mask.shape[0]
    w_before = segmented_exclusive_cumsum(weights, first)
    ws_before = segmented_exclusive_cumsum(weights * s, first)
    per_sample = 2.0 * weights * (s * w_before - ws_before) + weights**2 * ds / 3.0
    per_ray = jax.ops.segment_sum(per_sample, segment, n_rays + 1, indices_are_sorted=True)[:n_rays]
    return masked_mean(per_ray, mask)
