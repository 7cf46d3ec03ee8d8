"""Loading a trained run (``config.yaml``, ``train.json``, ``checkpoints/``) back into a usable field."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np
import optax
from omegaconf import DictConfig, OmegaConf

from sapling_jax.io.errors import InputError

from .checkpoint import fingerprint, latest_checkpoint, restore_checkpoint
from .field import RadianceField, init_field
from .occupancy import OccupancyGrid, init_grid
from .optim import make_optimizer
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
    model, params = init_field(jax.random.PRNGKey(0), scene.field)
    tx, _ = make_optimizer(cfg.nerf.optim, int(cfg.train.max_steps))
    ema = float(cfg.nerf.optim.ema) > 0
    template = {"params": params, "opt_state": tx.init(params), "pose_params": info.get("pose_template", {}),
                "pose_opt_state": optax.EmptyState(), "ema": params if ema else {},
                "grid": init_grid(int(cfg.nerf.occupancy.resolution)), "step": 0, "n_rays": 0}
    state = _restore_loose(info, template, fingerprint(shape_config(cfg)))
    return TrainedField(cfg, model, state["ema"] if ema else state["params"], state["grid"], scene,
                        state["pose_params"], summary, run_dir)


def _restore_loose(info: dict, template: dict, fp: str) -> dict:
    """Restore with the field parts typed by ``template`` and the pose parts as saved (plug-in pytrees)."""
    from flax import serialization

    if info.get("fingerprint") != fp:
        return restore_checkpoint(info, template, fp)  # raises the "another config" error
    raw = serialization.msgpack_restore(Path(info["path"]).read_bytes())
    out = {}
    for k in ("params", "opt_state", "ema", "grid", "step", "n_rays"):
        out[k] = serialization.from_state_dict(template[k], raw[k]) if k in raw else template[k]
    out["pose_params"] = raw.get("pose_params", {})
    return out
