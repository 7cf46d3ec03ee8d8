"""``tables``: a multirun sweep's eval jobs are grouped by their train overrides, seeds pooled."""

from __future__ import annotations

import json

import numpy as np
import yaml

from sapling_jax.pipeline.collect import collect_records, sweep_table


def test_sweep_jobs_group_by_overrides_without_seed(tmp_path):
    psnr = {}
    for n, (lr, seed) in enumerate([(a, s) for a in ("1e-2", "3e-3") for s in (0, 1)]):
        job = tmp_path / "sweep" / str(n)
        (job / ".hydra").mkdir(parents=True)
        (job / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(
            ["data=/d/transforms.json", f"nerf.optim.lr={lr}", f"train.seed={seed}", f"out={tmp_path}/sweep"]))
        ev = job / "eval"
        (ev / ".hydra").mkdir(parents=True)
        (ev / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([f"run={job}", "orbit_frames=0"]))
        psnr[(lr, seed)] = 20.0 + n
        (ev / "metrics.json").write_text(json.dumps({"psnr": psnr[(lr, seed)], "ssim": 0.5, "lpips": 0.3}))
    records = collect_records([tmp_path / "sweep"])
    assert len(records) == 4
    table = sweep_table(records, ["config"])
    assert len(table.rows) == 2
    for row in table.rows:
        lr = "1e-2" if "lr=1e-2" in row["config"] else "3e-3"
        v = np.array([psnr[(lr, 0)], psnr[(lr, 1)]])
        assert row["n"] == 2 and row["psnr"] == f"{v.mean():.4g} ± {v.std(ddof=1):.2g}"
        assert "orbit_frames" not in row["config"] and "seed" not in row["config"]  # shared, repeat keys dropped
