"""``sapling-jax synth preset=<tiny|demo|plot> out=DIR seed=0``: write a synthetic forest world."""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig

from sapling_jax.pipeline.app import stage_app
from sapling_jax.synth.world import synthesize

log = logging.getLogger("sapling_jax")


@stage_app("synth")
def main(cfg: DictConfig, out: Path) -> dict:
    summary = synthesize(str(cfg.preset), out, int(cfg.seed))
    t = summary["timing_s"]
    log.info(
        "synth %s seed=%d: %d sessions, %d domes in %.1f s → %s",
        summary["preset"],
        summary["seed"],
        len(summary["sessions"]),
        summary["n_domes"],
        t["total_s"],
        out,
    )
    print(
        f"synth {summary['preset']}: {len(summary['sessions'])} sessions, {summary['n_domes']} domes, "
        f"{t['total_s']:.1f} s → {out}"
    )
    return summary


if __name__ == "__main__":
    main()
