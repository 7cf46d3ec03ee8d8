"""Stage caching for ``run``: a stage is skipped when its outputs exist and match its config hash.

Each stage of a plot run writes into its own folder through :func:`run_cached`; the folder is
built in a temporary sibling and moved into place whole (``atomic_dir``), and a ``.stage.json``
stamp holding the stage's key is written inside it last. So a run killed mid-stage leaves either
the previous complete folder or nothing, never a half-written one, and a re-run recomputes only
stages whose stamp is missing or whose key changed (``force=True`` recomputes everything).

The key of a stage is the SHA-256 of its resolved configuration together with the keys of the
stages it consumes, so changing an upstream setting invalidates everything downstream of it.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sapling_jax.io.atomic import atomic_dir, jsonable, write_json

STAMP = ".stage.json"


def config_key(config: Any, upstream: list[str] | tuple[str, ...] = ()) -> str:
    """Stable hash of a (plain, JSON-able) config and the keys of upstream stages."""
    text = json.dumps({"config": jsonable(config), "upstream": list(upstream)}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class StageOutcome:
    """What happened to one stage: ``status`` is ``"done"``, ``"cached"`` or ``"failed"``."""

    name: str
    folder: Path
    key: str
    status: str
    seconds: float
    error: str | None = None
    result: dict | None = None
    cpu_seconds: float = 0.0  # process CPU time (all threads) the stage took: a load-robust figure beside ``seconds``


def read_stamp(folder: Path) -> dict | None:
    try:
        return json.loads((folder / STAMP).read_text())
    except (OSError, ValueError):
        return None


def run_cached(name: str, folder: Path, key: str, fn: Callable[[Path], dict | None], force: bool = False,
               log: Callable[[str], None] = print, atomic: bool = True) -> StageOutcome:
    """Run ``fn(folder) -> summary`` unless ``folder`` already holds a stamp with ``key``.

    With ``atomic`` (default) ``fn`` writes into a temporary folder that replaces ``folder``
    whole on success, stamp inside; ``fn`` must therefore record paths relative to its folder.
    With ``atomic=False`` (long stages that checkpoint and resume, like NeRF training) ``fn``
    writes into ``folder`` itself, keeps it consistent on its own, and the stamp is written last.
    """
    folder = Path(folder)
    stamp = read_stamp(folder)
    if not force and stamp is not None and stamp.get("key") == key:
        log(f"[{name}] cached ({folder})")
        return StageOutcome(name, folder, key, "cached", 0.0, result=stamp.get("result"))
    for stale in folder.parent.glob(f".{folder.name}.*.tmp"):  # left by a run that was killed here
        shutil.rmtree(stale, ignore_errors=True)
    t0, c0 = time.perf_counter(), time.process_time()
    why = "forced" if force and stamp else ("new" if stamp is None else f"config changed: {stamp.get('key')} → {key}")
    log(f"[{name}] running → {folder} ({why})")
    def finish(where: Path) -> tuple[dict, float, float]:
        result = fn(where) or {}
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
        write_json(where / STAMP, {"stage": name, "key": key, "seconds": seconds, "cpu_seconds": cpu,
                                   "result": result, "finished_unix": time.time()})
        return result, seconds, cpu

    if atomic:
        with atomic_dir(folder) as tmp:
            result, seconds, cpu = finish(tmp)
    else:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / STAMP).unlink(missing_ok=True)
        result, seconds, cpu = finish(folder)
    log(f"[{name}] done in {seconds:.1f} s (CPU {cpu:.1f} s)")
    return StageOutcome(name, folder, key, "done", seconds, result=result, cpu_seconds=cpu)
