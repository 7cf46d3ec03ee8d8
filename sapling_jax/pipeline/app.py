"""The one wrapper every stage's Hydra app goes through.

It gives each stage the same contract (DESIGN.md, command-line contract): outputs go to
``out=DIR`` (``out/<job number>`` in a multirun), bad input ends in one line on stderr and exit
code 2, and the stage's ``<stage>.json`` summary is written atomically.
"""

from __future__ import annotations

import functools
import logging
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from sapling_jax.io.errors import InputError

CONFIG_DIR = str(Path(__file__).resolve().parents[2] / "configs")

log = logging.getLogger("sapling_jax")


def output_dir(cfg: DictConfig) -> Path:
    """The job's output folder: Hydra's runtime output dir (``out`` or ``out/<n>`` in multirun)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except ValueError:  # called outside a Hydra app (tests, notebooks)
        return Path(cfg.out)


def only_hydra_files(out: Path) -> bool:
    """``out`` holds nothing but what Hydra writes before the stage runs (``.hydra/``, ``<job>.log``)."""
    return all(p.name == ".hydra" or (p.suffix == ".log" and p.is_file()) for p in out.iterdir())


def stage_app(config_name: str, stage: str | None = None
              ) -> Callable[[Callable[[DictConfig, Path], Any]], Callable[[], None]]:
    """Decorate ``fn(cfg, out_dir)`` into a Hydra ``main()`` with the stage contract.

    The returned ``main`` keeps ``main.run = fn`` and ``main.config_name``, so ``run``/``demo``
    chain exactly the stages a user runs by hand, each with its own composed config.
    """

    def wrap(fn: Callable[[DictConfig, Path], Any]) -> Callable[[], None]:
        @hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name=config_name)
        @functools.wraps(fn)
        def task(cfg: DictConfig) -> Any:
            out = output_dir(cfg)
            out.mkdir(parents=True, exist_ok=True)
            made_for_this_run = only_hydra_files(out)
            try:
                return fn(cfg, out)
            except InputError as err:
                print(f"sapling-jax {stage or config_name}: error: {err}", file=sys.stderr)
                if made_for_this_run:  # nothing but Hydra's own log and config: leave no folder behind
                    shutil.rmtree(out, ignore_errors=True)
                sys.exit(2)

        task.run = fn  # the undecorated stage, for orchestration: run(cfg, out_dir) -> summary
        task.config_name = config_name
        return task

    return wrap


def to_container(cfg: DictConfig) -> dict:
    """Resolved plain-dict copy of a config (for summaries and config hashes)."""
    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
