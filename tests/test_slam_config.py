"""``configs/slam/default.yaml`` mirrors ``MergeConfig()`` (the dataclass defaults are the source of truth)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from omegaconf import OmegaConf

from sapling_jax.slam.merge import MergeConfig

YAML = Path(__file__).resolve().parents[1] / "configs" / "slam" / "default.yaml"


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out |= _flat(v, f"{prefix}{k}.")
        else:
            out[prefix + k] = list(v) if isinstance(v, tuple | list) else v
    return out


def test_yaml_mirrors_the_dataclass_defaults_key_for_key():
    yaml = _flat(OmegaConf.to_container(OmegaConf.load(YAML)))
    code = _flat(asdict(MergeConfig()))
    assert sorted(yaml) == sorted(code)
    assert {k: v for k, v in yaml.items() if code[k] != v} == {}


def test_from_mapping_keeps_the_defaults_of_keys_not_given():
    cfg = MergeConfig.from_mapping({"registration": {"voxel_m": 0.5}, "metric_odometry": {"enabled": False}})
    assert cfg.registration.voxel_m == 0.5
    assert cfg.registration.max_corr_m == MergeConfig().registration.max_corr_m == 1.0  # the merge's, not the class's
    assert not cfg.metric_odometry.enabled and cfg.metric_odometry.registration.fine_corr_m == 0.1
    assert MergeConfig.from_mapping(OmegaConf.load(YAML)) == MergeConfig()


def test_unknown_odometry_mode_is_refused_before_any_work(tmp_path):
    import subprocess
    import sys

    import pytest

    from sapling_jax.io import InputError
    from sapling_jax.slam.merge import merge_sessions

    with pytest.raises(InputError, match="metric_odometry.mode: must be 'replace' or 'calibrate', got 'icp'"):
        merge_sessions([], {"metric_odometry": {"mode": "icp"}})  # the mode is checked first
    r = subprocess.run([sys.executable, "-m", "sapling_jax.cli", "merge", f"sessions=[{tmp_path}]",
                        "slam.metric_odometry.mode=icp", f"out={tmp_path / 'out'}"],
                       cwd=YAML.parents[2], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("sapling-jax merge: error:")]
    assert r.returncode == 2 and len(lines) == 1 and "metric_odometry.mode" in lines[0], r.stderr[-1500:]
    assert not [p.name for p in (tmp_path / "out").glob("*") if p.suffix != ".log" and p.name != ".hydra"]
