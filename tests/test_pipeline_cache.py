"""Stage cache: skipped when key matches, recomputed on change/force, never half-written when killed."""

from __future__ import annotations

import json

import pytest

from sapling_jax.pipeline.cache import STAMP, config_key, read_stamp, run_cached


def test_key_depends_on_config_and_upstream():
    a = config_key({"lr": 1e-2, "steps": 10})
    assert a == config_key({"steps": 10, "lr": 1e-2})  # order-free
    assert a != config_key({"lr": 1e-3, "steps": 10})
    assert a != config_key({"lr": 1e-2, "steps": 10}, upstream=["abc"])


def test_cached_stage_is_skipped_and_force_recomputes(tmp_path):
    calls = []

    def stage(folder):
        calls.append(folder)
        (folder / "product.txt").write_text("x")
        return {"value": len(calls)}

    out = tmp_path / "s"
    r1 = run_cached("s", out, "k1", stage, log=lambda _: None)
    r2 = run_cached("s", out, "k1", stage, log=lambda _: None)
    assert (r1.status, r2.status) == ("done", "cached") and len(calls) == 1
    assert r2.result == {"value": 1}
    assert run_cached("s", out, "k2", stage, log=lambda _: None).status == "done"
    assert run_cached("s", out, "k2", stage, force=True, log=lambda _: None).status == "done"
    assert len(calls) == 3 and (out / "product.txt").read_text() == "x"
    assert read_stamp(out)["key"] == "k2"


def test_killed_stage_leaves_previous_output_intact(tmp_path):
    out = tmp_path / "s"
    run_cached("s", out, "k1", lambda f: (f / "a.txt").write_text("old") and None, log=lambda _: None)

    def dies(folder):
        (folder / "a.txt").write_text("half")
        raise KeyboardInterrupt  # what a kill looks like to Python

    with pytest.raises(KeyboardInterrupt):
        run_cached("s", out, "k2", dies, log=lambda _: None)
    assert (out / "a.txt").read_text() == "old"
    assert json.loads((out / STAMP).read_text())["key"] == "k1"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_non_atomic_stage_without_stamp_is_rerun(tmp_path):
    out = tmp_path / "train"
    out.mkdir()
    (out / "checkpoint").write_text("step 50")  # a killed resumable stage: products but no stamp
    seen = []
    run_cached("train", out, "k", lambda f: seen.append((f / "checkpoint").read_text()) or {}, atomic=False,
               log=lambda _: None)
    assert seen == ["step 50"] and read_stamp(out)["key"] == "k"


def test_stamp_records_wall_and_cpu_seconds_of_the_work(tmp_path):
    import time

    def spin(folder):  # ~0.2 s of CPU work, then 0.2 s asleep (wall, not CPU)
        t = time.process_time()
        while time.process_time() - t < 0.2:
            pass
        time.sleep(0.2)

    r = run_cached("s", tmp_path / "s", "k", spin, log=lambda _: None)
    stamp = read_stamp(tmp_path / "s")
    assert stamp["cpu_seconds"] == pytest.approx(r.cpu_seconds)
    assert 0.2 <= r.cpu_seconds < r.seconds and r.seconds >= 0.4
    assert run_cached("s", tmp_path / "s", "k", spin, log=lambda _: None).cpu_seconds == 0.0  # cached: no work
