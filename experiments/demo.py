"""``sapling-jax demo out=DIR``: synthesise the demo world and run every level on it."""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig

from experiments.stage_registry import stage_functions
from sapling_jax.pipeline.app import stage_app
from sapling_jax.pipeline.cache import config_key, run_cached
from sapling_jax.pipeline.run import compose_stage, run_plot

log = logging.getLogger("sapling_jax.demo")


@stage_app("demo")
def main(cfg: DictConfig, out: Path) -> dict:
    stages = stage_functions()
    world = Path(cfg.plot)
    synth_cfg = compose_stage("synth", [f"preset={cfg.preset}", f"seed={cfg.seed}", f"out={world}"], cfg)
    run_cached("synth", world, config_key({"preset": cfg.preset, "seed": cfg.seed}),
               lambda where: stages["synth"](synth_cfg, where), force=bool(cfg.force), log=log.info)
    summary = run_plot(cfg, out, stages)
    print(f"demo: {summary['n_reconstructions']} reconstructions of {summary['n_saplings']} saplings in "
          f"{summary['seconds']:.0f} s, {len(summary['failures'])} failure(s)\n"
          f"report: {Path(summary['report']).resolve()}")
    return summary


if __name__ == "__main__":
    main()
