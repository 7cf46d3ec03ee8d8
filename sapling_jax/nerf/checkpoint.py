"""Atomic checkpoints of a training run: ``checkpoints/step_<n>.msgpack`` + ``checkpoints/latest.json``.

The state pytree is serialised with ``flax.serialization`` and written through ``sapling_jax.io``'s
atomic writers, so a killed run leaves either the previous or the new checkpoint. ``latest.json``
names the newest file and carries the fingerprint of the config that shapes the state (model,
sampler, data); restoring into a run with another fingerprint is an :class:`InputError`.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from flax import serialization

from sapling_jax.io.atomic import to_json, write_bytes, write_json
from sapling_jax.io.errors import InputError


def fingerprint(shape_cfg: dict) -> str:
    """SHA-1 of the canonical JSON of the config parts that determine the state's shapes and meaning."""
    return hashlib.sha1(to_json(shape_cfg).encode()).hexdigest()[:16]


def save_checkpoint(run_dir: Path, step: int, state: Any, meta: dict, keep: int = 2) -> Path:
    ckpt_dir = Path(run_dir) / "checkpoints"
    path = ckpt_dir / f"step_{step:08d}.msgpack"
    write_bytes(path, serialization.to_bytes(state))
    write_json(ckpt_dir / "latest.json", {"step": step, "file": path.name, **meta})
    for old in sorted(ckpt_dir.glob("step_*.msgpack"))[:-keep]:
        old.unlink()
    return path


def latest_checkpoint(run_dir: Path) -> dict | None:
    """``latest.json`` of a run (with ``path``), or None when the run has no checkpoint."""
    info_path = Path(run_dir) / "checkpoints" / "latest.json"
    if not info_path.exists():
        return None
    try:
        info = json.loads(info_path.read_text())
    except json.JSONDecodeError as err:
        raise InputError(info_path, f"unreadable checkpoint index: {err}") from err
    info["path"] = info_path.parent / info["file"]
    if not info["path"].exists():
        raise InputError(info["path"], "checkpoint named by latest.json is missing")
    return info


def restore_checkpoint(info: dict, template: Any, expected_fingerprint: str) -> Any:
    """The state saved at ``info['path']`` restored into the structure of ``template``."""
    if info.get("fingerprint") != expected_fingerprint:
        raise InputError(info["path"], "checkpoint is from another config (model/sampler/data differ: "
                                       f"fingerprint {info.get('fingerprint')} vs {expected_fingerprint})")
    try:
        return serialization.from_bytes(template, Path(info["path"]).read_bytes())
    except (ValueError, KeyError, TypeError) as err:
        raise InputError(info["path"], f"checkpoint does not match the model: {err}") from err
