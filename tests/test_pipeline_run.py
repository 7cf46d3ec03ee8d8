"""``sapling-jax run`` end to end on the tiny synthetic world: killed and resumed, cached, reported.

The run is killed (SIGKILL) once the map level is finished, re-run to completion, and run a third
time. Checked against what the world knows and what a user looks at: every stage that had finished
before the kill is reused, nothing half-written is left, the tables hold real numbers, the traits
table carries the ground truth beside the NeRF, the GeoJSON puts the sapling in Wytham Woods, and the
HTML report renders all of its images in headless Chromium.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import chromium_image_check

# A 40-step field is a fog, not a sapling; a positive density bias makes that fog dense enough to export, which is
# all the mechanics under test need (quality is measured elsewhere).
FAST = ["sfm_mode=slam", "nerf.model.density_bias=1.0",
        'stage_overrides.train=["train.max_steps=40","train.log_every=20"]',
        'stage_overrides.eval=["orbit_frames=4"]', 'stage_overrides.export=["acc_threshold=0.5","depth_stride=2"]']


def _cmd(plot: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "sapling_jax.cli", "run", f"plot={plot}", f"out={out}", *FAST]


@pytest.mark.slow
def test_run_killed_resumed_cached_and_reported(tiny_world, tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(_cmd(tiny_world, out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    stamp = out / "map" / "merge" / ".stage.json"
    t0 = time.time()
    while not stamp.exists() and proc.poll() is None and time.time() - t0 < 600:
        time.sleep(0.5)
    assert stamp.exists(), "merge never finished"
    proc.send_signal(signal.SIGKILL)
    proc.wait()

    done = subprocess.run(_cmd(tiny_world, out), capture_output=True, text=True, env=env, timeout=1200)
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads((out / "run.json").read_text())
    status = {(s["stage"], s["folder"]): s["status"] for s in summary["stages"]}
    assert status[("merge", "map/merge")] == "cached"
    assert all(v == "cached" for (st, _), v in status.items() if st == "georef")
    assert summary["failures"] == [], summary["failures"]
    assert summary["n_reconstructions"] == 2  # one sapling, two sessions
    assert not list(out.rglob(".*.tmp")), "temporary folders left behind"
    (change,) = out.rglob("change.json")  # the two sessions' skeletons come from their traits stages
    source = json.loads(change.read_text())["traits_source"]
    assert {Path(v).name for v in source.values()} == {"traits"} and source["before"] != source["after"]

    again = subprocess.run(_cmd(tiny_world, out), capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert json.loads((out / "run.json").read_text())["n_done"] == 0  # everything reused

    nvs = list(csv.DictReader(open(out / "report" / "table_nvs.csv")))
    assert len(nvs) >= 2 and all(10.0 < float(r["psnr"]) < 60.0 for r in nvs if r["sapling"] != "mean")
    assert all(0.0 <= float(r["lpips"]) <= 1.0 for r in nvs if r["sapling"] != "mean")
    traits = list(csv.DictReader(open(out / "report" / "table_traits.csv")))
    sources = {r["source"] for r in traits}
    assert {"nerf", "truth"} <= sources
    truth = json.loads((tiny_world / "ground_truth" / "saplings" / "s01" / "summer" / "traits.json").read_text())
    row = next(r for r in traits if r["source"] == "truth" and r["session"] == "2026-07")
    assert abs(float(row["height_m"]) - truth["height_m"]) < 1e-9

    geo = json.loads((out / "saplings.geojson").read_text())
    lon, lat = geo["features"][0]["geometry"]["coordinates"]
    assert -1.45 < lon < -1.2 and 51.7 < lat < 51.85  # Wytham Woods, within the GNSS-fit accuracy

    ok, broken = chromium_image_check(out / "report" / "report.html")
    assert broken == 0 and ok >= 6
