"""``sapling-jax tables runs=[…]``: many runs (a sweep) collected into one table, mean ± std.

A *record* is one evaluated NeRF (an ``eval`` folder's ``metrics.json``, with the ``traits.json``
beside it in a plot run). Its *configuration* is read from the nearest Hydra job folder above it
(``.hydra/overrides.yaml``: what that job changed from the defaults); keys that only pick a repeat
— the seed and output folders — are dropped, so the repeats of one configuration group together.
"""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from sapling_jax.io import InputError
from sapling_jax.pipeline.tables import Table, mean_std_table

METRICS = ("psnr", "ssim", "lpips", "train_seconds", "samples_per_second")
TRAITS = ("height_m", "lwr", "bifurcations_deg3")
REPEAT_KEYS = ("seed=", "train.seed=", "out=", "hydra.", "plot=", "run=")


def job_overrides(path: Path, top: Path) -> list[str]:
    """Overrides of every Hydra job from ``path`` up to ``top`` (an ``eval`` job inside a ``train`` job
    contributes both), keys that only pick a repeat or a folder removed."""
    found: set[str] = set()
    for folder in [path, *path.parents]:
        f = folder / ".hydra" / "overrides.yaml"
        if f.exists():
            items = yaml.safe_load(f.read_text()) or []
            found |= {o for o in items if not o.lstrip("+~").startswith(REPEAT_KEYS)}
        if folder == top:
            break
    return sorted(found)


def collect_records(runs: list[str | Path]) -> list[dict]:
    """One record per ``metrics.json`` found under each run folder."""
    records = []
    for run in runs:
        run = Path(run)
        if not run.is_dir():
            raise InputError(run, "not a run folder")
        found = sorted(run.rglob("metrics.json"))
        if not found:
            raise InputError(run, "no metrics.json below it (was `eval` run?)")
        for m in found:
            metrics = json.loads(m.read_text())
            rec = {"run": run.name, "config": " ".join(job_overrides(m.parent, run)) or "(defaults)",
                   "path": str(m.parent), **{k: metrics.get(k) for k in METRICS}}
            traits = m.parent.parent / "traits" / "traits.json"
            if traits.exists():
                t = json.loads(traits.read_text())
                rec.update({k: t.get(k) for k in TRAITS})
            parts = m.parent.relative_to(run).parts
            if "saplings" in parts:  # plot runs: saplings/<id>/<session>/eval
                i = parts.index("saplings")
                rec["sapling"], rec["session"] = parts[i + 1], parts[i + 2]
            records.append(rec)
    # show only what differs between the records: overrides shared by all of them say nothing
    common = set.intersection(*(set(r["config"].split()) for r in records)) if len(records) > 1 else set()
    for r in records:
        r["config"] = " ".join(o for o in r["config"].split() if o not in common) or "(shared)"
    return records


def sweep_table(records: list[dict], by: list[str]) -> Table:
    metrics = [k for k in (*METRICS, *TRAITS) if any(r.get(k) is not None for r in records)]
    return mean_std_table(records, by, metrics, caption=f"{len(records)} evaluated runs, mean ± std over repeats")
