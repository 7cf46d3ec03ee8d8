"""``sapling-jax change before=CLOUD after=CLOUD out=DIR``: change of one sapling between two sessions.

Writes ``change.json`` (``T_B_A``, ICP fit, cloud-to-cloud distances, lost/new branches with their
locations, trait deltas, KDE Jensen–Shannon distance), ``change-<name>.png`` (before red, after yellow,
lost branches circled) and the two ``traits-*.json`` records.
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig

from experiments.traits import measure_file
from sapling_jax.io import write_figure, write_json
from sapling_jax.pipeline.app import stage_app, to_container
from sapling_jax.traits.change import ChangeParams, detect_change
from sapling_jax.traits.plots import change_figure

log = logging.getLogger("sapling_jax.change")


@stage_app("change")
def main(cfg: DictConfig, out: Path) -> dict:
    before_path, after_path = Path(cfg.before), Path(cfg.after)
    name = cfg.name or f"{before_path.stem}-{after_path.stem}"
    tcfg = to_container(cfg.traits)
    cb, tb = measure_file(before_path, tcfg, "before", bool(cfg.progress))
    ca, ta = measure_file(after_path, tcfg, "after", bool(cfg.progress))
    ch = detect_change(cb.xyz, tb, ca.xyz, ta, ChangeParams(**to_container(cfg.change)), cb.labels, ca.labels)
    after_in_B = ca.transformed(ch.T_B_A).xyz
    fig = change_figure(cb.xyz, after_in_B, [b.base_xyz for b in ch.lost], [b.base_xyz for b in ch.new],
                        f"{name}: {len(ch.lost)} lost, {len(ch.new)} new branches")
    write_figure(out / f"change-{name}.png", fig)
    write_json(out / "traits-before.json", tb.summary())
    write_json(out / "traits-after.json", ta.summary())
    summary = {"before": str(before_path), "after": str(after_path), **ch.summary(),
               "config": {"change": to_container(cfg.change), "traits": tcfg}}
    write_json(out / "change.json", summary)
    log.info("%s: %d lost, %d new branches, dLWR %.2f, KDE JS %.3f", name, len(ch.lost), len(ch.new),
             ch.deltas["delta_lwr"], ch.kde_js)
    return summary


if __name__ == "__main__":
    main()
