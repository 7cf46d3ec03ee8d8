"""Schedules for pose refinement: learning rates for ``S`` and ``δ`` and coarse-to-fine level weights.

Hash grids make pose gradients noisy (trilinear weights at fine levels flip between cells), so pose
refinement is annealed: the pose learning rate can wait ``delay_frac`` of training and then decays
exponentially (BARF: 1e-3 → 1e-5), and the field's levels can be faded in coarse-to-fine with the
BARF weights ``w_l(α) = (1 − cos(π·clip(α − l, 0, 1)))/2``, ``α = L·(p − p0)/(p1 − p0)`` for training
progress ``p`` (all levels on when ``p1 ≤ p0``).
"""

from __future__ import annotations

import jax.numpy as jnp
import optax


def pose_lr_schedule(lr: float, lr_final: float, max_steps: int, delay_frac: float = 0.0) -> optax.Schedule:
    """0 for the first ``delay_frac·max_steps`` steps, then ``lr → lr_final`` exponentially to ``max_steps``."""
    max_steps = max(int(max_steps), 1)
    delay = int(round(delay_frac * max_steps))
    n = max(max_steps - delay, 1)
    decay = optax.exponential_decay(lr, n, lr_final / lr if lr > 0 else 1.0)
    if delay == 0:
        return decay
    return optax.join_schedules([optax.constant_schedule(0.0), decay], [delay])


def c2f_level_weights(step, max_steps: int, n_levels: int, start_frac: float = 0.0,
                      end_frac: float = 0.0) -> jnp.ndarray:
    """BARF weights ``(L,)`` in ``[0, 1]`` for the hash levels at ``step`` (jit-safe in ``step``).

    Level 0 is always on; level ``l`` fades in while ``α`` passes ``[l, l+1]``."""
    if end_frac <= start_frac:
        return jnp.ones(n_levels, jnp.float32)
    p = jnp.asarray(step, jnp.float32) / max(int(max_steps), 1)
    alpha = n_levels * (p - start_frac) / (end_frac - start_frac)
    x = jnp.clip(alpha - jnp.arange(n_levels, dtype=jnp.float32), 0.0, 1.0)
    w = (1.0 - jnp.cos(jnp.pi * x)) / 2.0
    return w.at[0].set(1.0)


def c2f_feature_weights(step, max_steps: int, n_levels: int, n_features: int, start_frac: float = 0.0,
                        end_frac: float = 0.0) -> jnp.ndarray:
    """The level weights repeated per feature, ``(L·F,)``, to multiply the hash encoding's output."""
    return jnp.repeat(c2f_level_weights(step, max_steps, n_levels, start_frac, end_frac), n_features)
