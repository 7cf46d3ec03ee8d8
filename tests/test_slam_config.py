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
