"""Camera poses the trainer renders from: the pose plug-in protocol and its default, fixed poses.

A plug-in (the joint coupling, ``sapling_jax.coupling``) provides ``init(frames) -> params`` (a pytree),
``camera_poses(params, cam_idx) -> (R (B, 3, 3), t (B, 3))`` in JAX (OpenCV camera → the frames' local,
re-centred frame), ``loss(params, step) -> scalar`` (tie/prior terms added to the photometric loss) and
``optimizer() -> optax.GradientTransformation`` (its own optimiser). The trainer calls
``camera_poses`` inside its jitted step, so the photometric gradients reach the pose parameters.
Optionally ``level_weights(step, n_levels) -> (L,) | None``: coarse-to-fine weights of the hash levels
used while training (BARF; the field sees them as its ``c2f`` variables), None = all levels on.

Optionally, so that the next scene reuses the compiled training step (its per-scene arrays data, not constants
of the program): ``device_data(params, rows) -> (params', data)``, the parameters and the plug-in's arrays (a
pytree) padded to ``rows`` frames (the appearance table's rows); the trainer then calls
``camera_poses(params', cam_idx, data)`` and ``loss(params', step, data)`` in the step and ``trim(params')`` for
the real frames' parameters at the end; ``program_key() -> hashable``, everything else the step takes from the
plug-in (its config): scenes with equal keys and shapes share the compiled step.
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

    def camera_poses(self, params: Any, cam_idx: jax.Array, data: dict | None = None
                     ) -> tuple[jax.Array, jax.Array]:
        if data is None:
            T = jnp.asarray(self.T, jnp.float32)
            return T[cam_idx, :3, :3], T[cam_idx, :3, 3]
        return data["R"][cam_idx], data["t"][cam_idx]

    def loss(self, params: Any, step: jax.Array, data: dict | None = None) -> jax.Array:
        return jnp.zeros((), jnp.float32)

    def device_data(self, params: dict, rows: int) -> tuple[dict, dict]:
        """``R, t`` of the poses padded to ``rows`` with the identity (never drawn)."""
        T = np.concatenate([self.T, np.repeat(np.eye(4)[None], rows - len(self.T), 0)])
        T = jnp.asarray(T, jnp.float32)
        return params, {"R": T[:, :3, :3], "t": T[:, :3, 3]}

    def trim(self, params: dict) -> dict:
        return params

    def program_key(self) -> tuple:
        return (type(self).__name__,)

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
