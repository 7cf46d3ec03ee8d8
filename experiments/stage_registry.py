"""The stage functions ``run`` and ``demo`` chain: each stage app's undecorated ``run(cfg, out)``."""

from __future__ import annotations

import importlib

#: pipeline stage name -> module in experiments/
MODULES = {"synth": "synth", "georef": "georef", "merge": "merge", "domes": "domes", "sfm": "sfm",
           "train": "train", "eval": "eval", "export": "export", "traits": "traits", "change": "change",
           "compare": "compare"}


def stage_functions() -> dict:
    """``{stage: run(cfg, out)}`` for every stage app (see ``sapling_jax.pipeline.app.stage_app``)."""
    out = {}
    for stage, module_name in MODULES.items():
        module = importlib.import_module(f"experiments.{module_name}")
        app = module._app() if hasattr(module, "_app") else module.main
        out[stage] = app.run
    return out
