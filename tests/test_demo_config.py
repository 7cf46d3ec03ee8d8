"""The demo's small-resolution settings reach the stages they are meant for (a typo in a key would be lost)."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from sapling_jax.pipeline.app import CONFIG_DIR


@pytest.fixture(scope="module")
def demo_cfg():
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        yield compose(config_name="demo", overrides=["out=/tmp/unused"])


def test_every_demo_override_is_a_key_of_its_stage(demo_cfg):
    from sapling_jax.pipeline.run import compose_stage

    for stage, overrides in demo_cfg.stage_overrides.items():
        cfg = compose_stage(stage, [], demo_cfg)  # hydra refuses an override of a key the stage lacks
        for o in overrides:
            key, value = o.split("=", 1)
            assert str(OmegaConf.select(cfg, key)) == value, (stage, o)


def test_demo_traits_reach_the_traits_compare_and_change_stages(demo_cfg):
    from sapling_jax.pipeline.run import compose_stage

    for stage in ("traits", "compare", "change"):
        cfg = compose_stage(stage, [], demo_cfg)
        assert cfg.traits.accurate.max_points == demo_cfg.traits.accurate.max_points == 30000
        assert cfg.traits.segmentation.max_points == 30000
        assert cfg.traits.accurate.down_sample == 0.008  # the paper's voxel stays the starting point


def test_a_stage_override_inside_a_shared_group_survives_the_run_groups(demo_cfg):
    """The pipeline passes the LiDAR ground to traits as ``traits.ground_z=…``; copying the run's ``traits`` group
    over the stage's used to drop it, so the demo's heights were measured above the cloud's lowest point."""
    from sapling_jax.pipeline.run import compose_stage

    cfg = compose_stage("traits", ["cloud=/tmp/x.ply", "traits.ground_z=-1.25"], demo_cfg)
    assert cfg.traits.ground_z == -1.25
    assert cfg.traits.accurate.max_points == demo_cfg.traits.accurate.max_points  # the run's group still applies
    plain = compose_stage("traits", ["cloud=/tmp/x.ply"], demo_cfg).traits
    assert plain.get("ground_z") is None
