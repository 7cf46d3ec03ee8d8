"""``sapling-jax run plot=DIR out=DIR``: every level for one plot (see :mod:`sapling_jax.pipeline.run`)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from experiments.stage_registry import stage_functions
from sapling_jax.pipeline.app import stage_app
from sapling_jax.pipeline.run import run_plot


@stage_app("config", stage="run")
def main(cfg: DictConfig, out: Path) -> dict:
    summary = run_plot(cfg, out, stage_functions())
    print(f"run: {summary['n_reconstructions']} reconstructions of {summary['n_saplings']} saplings, "
          f"{summary['n_done']} stages run, {summary['n_cached']} cached, {len(summary['failures'])} failed, "
          f"{summary['seconds']:.0f} s\nreport: {summary['report']}")
    return summary


if __name__ == "__main__":
    main()
