"""Camera poses the trainer renders from: the pose plug-in protocol and its default, fixed poses.

A plug-in (the joint coupling, ``sapling_jax.coupling``) provides ``init(frames) -> params`` (a pytree),
``camera_poses(params, cam_idx) -> (R (B, 3, 3), t (B, 3))`` in JAX (OpenCV camera → the frames' local,
re-centred frame), ``loss(params, step) -> scalar`` (tie/prior terms added to the photometric loss) and
``optimizer() -> optax.GradientTransformation`` (its own optimiser). The trainer calls
``camera_poses`` inside its jitted step, so the photometric gradients reach the pose parameters.
Optionally ``level_weights(step, n_levels) -> (L,) | None``: coarse-to-fine weights of the hash levels
used while training (BARF; the field sees them as its ``c2f`` variables), None = all levels on.
"""

from __future__ import annotations

from typing import Any, Protocol

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sapling_jax.io.frames import Frames


class PosePlugin(Protocol):
    def init(self, frames: Frames) -> Any: ...

    def camera_poses(self, params: Any, cam_idx: jax.Array) -> tuple[jax.Array, jax.Array]: ...

    def loss(self, params: Any, step: jax.Array) -> jax.Array: ...

    def optimizer(self) -> optax.GradientTransformation: ...


class FixedPoses:
    """The default: the frames' own poses ``T_local_cam``, no parameters, no loss."""

    def __init__(self, T_local_cam: np.ndarray | None = None):
        self.T = None if T_local_cam is None else np.asarray(T_local_cam, np.float64)

    def init(self, frames: Frames) -> dict:
        self.T = np.asarray(frames.T_frame_cam, np.float64)
        return {}

    def camera_poses(self, params: Any, cam_idx: jax.Array) -> tuple[jax.Array, jax.Array]:
        T = jnp.asarray(self.T, jnp.float32)
        return T[cam_idx, :3, :3], T[cam_idx, :3, 3]

    def loss(self, params: Any, step: jax.Array) -> jax.Array:
        return jnp.zeros((), jnp.float32)

    def optimizer(self) -> optax.GradientTransformation:
        return optax.identity()

    def level_weights(self, step: jax.Array, n_levels: int) -> jax.Array | None:
        return None


def field_variables(params: Any, plugin: Any, step: jax.Array, n_levels: int) -> Any:
    """The field's variables for a training step: ``params`` plus the plug-in's coarse-to-fine level
    weights as the ``c2f`` collection (not a parameter: no gradient, no optimiser state)."""
    fn = getattr(plugin, "level_weights", None)
    w = None if fn is None else fn(step, n_levels)
    return params if w is None else {**params, "c2f": {"level_weights": w}}
