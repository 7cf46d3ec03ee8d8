"""``sapling-jax demo`` against its budget: wall and CPU time, per-stage seconds beside the 15-min limit.

    python benchmarks/demo.py --out /tmp/demo            # run the demo (fresh folder), then report
    python benchmarks/demo.py --report /tmp/demo         # report a finished demo folder only
    python benchmarks/demo.py --report /tmp/demo --before /tmp/old_demo   # per-stage before/after

Per-stage seconds come from the run's ``run.json`` and the synth stamp (``world/.stage.json``); CPU
time is the demo process's (user + system, children included) and the load average is printed
beside it, since wall time on a shared machine says little on its own.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

LIMIT_S = 15 * 60


def stage_seconds(out: Path, key: str = "seconds") -> dict[str, list[float]]:
    """``{stage: [seconds of each of its folders]}`` of a demo folder, from each folder's stamp, so a stage
    cached from an earlier invocation (e.g. a resumed demo) still counts with the seconds it took.
    ``key="cpu_seconds"``: the CPU time instead (stamps that predate it count 0)."""
    per: dict[str, list[float]] = defaultdict(list)
    folders = ["world", *dict.fromkeys(s["folder"] for s in json.loads((out / "run.json").read_text())["stages"])]
    for folder in folders:
        stamp = out / folder / ".stage.json"
        if stamp.exists():
            s = json.loads(stamp.read_text())
            per[s["stage"]].append(float(s.get(key, 0.0)))
    return dict(per)


def report(out: Path, before: Path | None = None) -> float:
    """Print the per-stage table (and the before column); returns the total of the stages."""
    now, cpu = stage_seconds(out), stage_seconds(out, "cpu_seconds")
    old = stage_seconds(before) if before else {}
    names = list(dict.fromkeys([*now, *old]))
    print(f"{'stage':<12} {'runs':>4} {'seconds (each)':<34} {'total':>7} {'CPU':>7}"
          + ("   before total" if old else ""))
    for name in names:
        each = now.get(name, [])
        line = (f"{name:<12} {len(each):>4} {' '.join(f'{s:.0f}' for s in each):<34} {sum(each):>7.0f} "
                f"{sum(cpu.get(name, [])):>7.0f}")
        if old:
            line += f"   {sum(old.get(name, [])):>7.0f}  ({' '.join(f'{s:.0f}' for s in old.get(name, []))})"
        print(line)
    total = sum(sum(v) for v in now.values())
    print(f"{'all stages':<12} {'':>4} {'':<34} {total:>7.0f} {sum(sum(v) for v in cpu.values()):>7.0f}"
          f"   limit {LIMIT_S} s"
          + (f"   before {sum(sum(v) for v in old.values()):.0f} s" if old else ""))
    run = json.loads((out / "run.json").read_text())
    print(f"reconstructions {run['n_reconstructions']} of {run['n_saplings']} saplings, "
          f"{len(run['failures'])} failure(s); report {run['report']}")
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="run the demo into this (new) folder")
    ap.add_argument("--report", type=Path, help="only report this finished demo folder")
    ap.add_argument("--before", type=Path, help="a previous demo folder to compare per stage")
    ap.add_argument("overrides", nargs="*", help="extra demo overrides (key=value)")
    args = ap.parse_args()
    if args.report:
        report(args.report, args.before)
        return
    if args.out is None:
        ap.error("--out or --report")
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "sapling_jax.cli", "demo", f"out={args.out}", *args.overrides])
    wall = time.perf_counter() - t0
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    load1 = os.getloadavg()
    if proc.returncode != 0:
        sys.exit(f"demo failed with exit code {proc.returncode}")
    report(args.out, args.before)
    print(f"demo wall {wall:.0f} s ({wall / 60:.1f} min) vs limit {LIMIT_S} s; CPU user {ru.ru_utime:.0f} s + "
          f"system {ru.ru_stime:.0f} s on {os.cpu_count()} cores; load average before {load0[0]:.1f}, "
          f"after {load1[0]:.1f} (1 min), {load1[2]:.1f} (15 min)")


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/demo.py")
