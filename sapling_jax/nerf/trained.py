"""Loading a trained run (``config.yaml``, ``train.json``, ``checkpoints/``) back into a usable field.

Nothing is initialised to load a run: the parameter and grid templates are abstract (``jax.eval_shape``), the
optimiser state is never built (inference does not need it), and every restored array is checked against its
template's shape. A fresh field init plus Adam init cost 6.8 CPU s (27 s wall on the shared 2-core machine) for
the ``nerf=cpu`` model, mostly XLA compiles; see ``tests/test_nerf_train.py`` for the round trip."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np
from omegaconf import DictConfig, OmegaConf

from sapling_jax.io.errors import InputError

from .checkpoint import fingerprint, latest_checkpoint, restore_checkpoint
from .field import RadianceField, init_field
from .occupancy import OccupancyGrid, init_grid
from .scene import SceneSetup, scene_setup, shape_config


@dataclass
class TrainedField:
    """A run's field (EMA weights when trained with EMA), grid and specs, plus ``summary`` = train.json."""

    cfg: DictConfig
    model: RadianceField
    params: Any
    grid: OccupancyGrid
    scene: SceneSetup
    pose_params: Any
    summary: dict
    run_dir: Path


def load_trained(run_dir: str | Path) -> TrainedField:
    """The latest checkpoint of ``run_dir``; :class:`InputError` when the run is incomplete."""
    run_dir = Path(run_dir)
    for name in ("config.yaml", "train.json"):
        if not (run_dir / name).exists():
            raise InputError(run_dir / name, "not a finished training run (file missing)")
    cfg = OmegaConf.load(run_dir / "config.yaml")
    summary = json.loads((run_dir / "train.json").read_text())
    info = latest_checkpoint(run_dir)
    if info is None:
        raise InputError(run_dir / "checkpoints", "run has no checkpoint")
    scene = scene_setup(cfg.nerf, np.asarray(summary["aabb"]), int(summary["n_train_images"]))
    model = RadianceField(scene.field)
    params = jax.eval_shape(lambda k: init_field(k, scene.field)[1], jax.random.PRNGKey(0))
    ema = float(cfg.nerf.optim.ema) > 0
    template = {"params": params, "ema": params if ema else {},
                "grid": jax.eval_shape(lambda: init_grid(int(cfg.nerf.occupancy.resolution)))}
    state = _restore_loose(info, template, fingerprint(shape_config(cfg)))
    return TrainedField(cfg, model, state["ema"] if ema else state["params"], state["grid"], scene,
                        state["pose_params"], summary, run_dir)


def _restore_loose(info: dict, template: dict, fp: str) -> dict:
    """Restore the field parts typed by the abstract ``template`` (shapes checked) and the pose parts as saved
    (plug-in pytrees); the optimiser state in the file is skipped."""
    from flax import serialization

    if info.get("fingerprint") != fp:
        restore_checkpoint(info, template, fp)  # raises the "another config" error
    path = Path(info["path"])
    try:
        raw = serialization.msgpack_restore(path.read_bytes())
        out = {k: serialization.from_state_dict(template[k], raw[k]) for k in template}
    except (ValueError, KeyError, TypeError) as err:
        raise InputError(path, f"checkpoint does not match the model: {err}") from err
    for (where, want), got in zip(jax.tree_util.tree_flatten_with_path(template)[0], jax.tree_util.tree_leaves(out),
                                  strict=True):
        if tuple(np.shape(got)) != tuple(want.shape):
            raise InputError(path, f"checkpoint array {jax.tree_util.keystr(where)} is {np.shape(got)}, "
                                   f"the model needs {tuple(want.shape)}")
    out = jax.tree_util.tree_map(lambda want, got: jax.numpy.asarray(got, want.dtype), template, out)
    out["pose_params"] = raw.get("pose_params", {})
    return out
