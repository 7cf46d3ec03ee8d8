"""Optimiser of the field: optax Adam (β = (0.9, 0.99), ε = 1e-15) with instant-ngp's schedule,
L2 weight decay on the MLP kernels only (not the hash tables or embeddings), optional EMA of weights.

Schedules (``optim.schedule``): ``step`` (× ``decay_factor`` every ``decay_every`` steps after
``decay_start``, instant-ngp), ``exponential`` (``lr → lr_final`` over ``max_steps``), ``constant``;
all after a linear warm-up of ``warmup_steps``.
"""

from __future__ import annotations

import jax
import optax


def lr_schedule(cfg, max_steps: int) -> optax.Schedule:
    lr = float(cfg.lr)
    kind = str(cfg.schedule)
    if kind == "step":
        start, every = int(cfg.decay_start), int(cfg.decay_every)
        bounds = {start + i * every: float(cfg.decay_factor) for i in range(max(0, (max_steps - start) // every + 1))}
        main = optax.piecewise_constant_schedule(lr, bounds)
    elif kind == "exponential":
        main = optax.exponential_decay(lr, max(max_steps, 1), float(cfg.lr_final) / lr)
    elif kind == "constant":
        main = optax.constant_schedule(lr)
    else:
        raise ValueError(f"unknown optim.schedule {kind!r} (step | exponential | constant)")
    warm = int(cfg.warmup_steps)
    if warm <= 0:
        return main
    return optax.join_schedules([optax.linear_schedule(lr * 0.01, lr, warm), main], [warm])


def decay_mask(params):
    """True for MLP kernels (``Dense`` weights), False for hash tables, embeddings, exposures, biases."""
    def is_kernel(path, _):
        return any(getattr(k, "key", None) == "kernel" for k in path)
    return jax.tree_util.tree_map_with_path(is_kernel, params)


def make_optimizer(cfg, max_steps: int) -> tuple[optax.GradientTransformation, optax.Schedule]:
    """``(tx, schedule)`` from the ``nerf.optim`` config."""
    sched = lr_schedule(cfg, max_steps)
    tx = optax.chain(
        optax.add_decayed_weights(float(cfg.weight_decay), mask=decay_mask),  # L2 on the gradient
        optax.scale_by_adam(b1=float(cfg.b1), b2=float(cfg.b2), eps=float(cfg.eps)),
        optax.scale_by_learning_rate(sched),
    )
    return tx, sched


def ema_update(ema, params, decay: float):
    """``ē ← decay·ē + (1 − decay)·θ``."""
    return jax.tree_util.tree_map(lambda e, p: decay * e + (1.0 - decay) * p, ema, params)
