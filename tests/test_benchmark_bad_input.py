"""The benchmark scripts turn a missing world or data file into one line on stderr and exit 2, as the stages do."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("args", [["benchmarks/skeleton.py", "{missing}"],
                                  ["benchmarks/pc_skeletor_lbc.py", "{missing}"],
                                  ["benchmarks/sfm.py", "synth", "--world", "{missing}", "--merge", "{missing}"]])
def test_missing_world_is_one_line_and_exit_2(tmp_path, args):
    missing = str(tmp_path / "no_world")
    proc = subprocess.run([sys.executable, *[a.format(missing=missing) for a in args]], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith(f"{args[0]}: error:") and "no_world" in lines[0], proc.stderr


def test_a_wood_fit_on_no_saplings_is_refused_before_any_work(tmp_path):
    out = tmp_path / "model.yaml"
    proc = subprocess.run([sys.executable, "benchmarks/traits.py", "fit", "--n-saplings", "0", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines()[-1].endswith("argument --n-saplings: must be >= 1, got 0")
    assert not out.exists()


@pytest.mark.parametrize("flag,value", [("--winter-weight", "-1.5"), ("--smooth-rounds", "-2")])
def test_a_wood_fit_with_a_negative_weight_or_round_count_is_refused(tmp_path, flag, value):
    out = tmp_path / "model.yaml"
    proc = subprocess.run([sys.executable, "benchmarks/traits.py", "fit", flag, value, "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines()[-1].endswith(f"argument {flag}: must be >= 0, got {value}")
    assert not out.exists()
