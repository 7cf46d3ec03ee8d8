"""``sapling-jax tables runs=[DIR,…] out=DIR``: a sweep's runs in one table (mean ± std)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from sapling_jax.io import write_json
from sapling_jax.pipeline.app import stage_app
from sapling_jax.pipeline.collect import collect_records, sweep_table
from sapling_jax.pipeline.tables import to_markdown, write_table


@stage_app("tables")
def main(cfg: DictConfig, out: Path) -> dict:
    runs = [cfg.runs] if isinstance(cfg.runs, str) else list(cfg.runs)
    records = collect_records(runs)
    table = sweep_table(records, list(cfg.by))
    paths = write_table(table, out / "tables")
    summary = {"n_records": len(records), "n_groups": len(table.rows), "records": records,
               "tables": [str(p) for p in paths]}
    write_json(out / "tables.json", summary)
    print(to_markdown(table))
    return summary


if __name__ == "__main__":
    main()
