"""The TLS reference of a sapling in ``sapling-jax run``: cut to its column once, measured once, reused by compare.

Ground truth: an analytic tree (known height 1.15 m and 3 bifurcations, see ``test_traits``) inside a scan that
also holds a neighbour tree and an overhanging canopy, which the column must leave out.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf
from test_traits import TREE_BIFURCATIONS, analytic_tree

from sapling_jax.eval.cloud_metrics import reference_column
from sapling_jax.io import Cloud, InputError, read_cloud, write_cloud

FAST = ["traits.segmentation.down_sample=0.01", "progress=false"]
CENTRE = np.array([2.0, -1.0, 0.0])


def _scan() -> tuple[Cloud, int]:
    """The analytic tree at ``CENTRE``, a neighbour tree 1.5 m away and a canopy sheet at 3 m over both."""
    rng = np.random.default_rng(0)
    tree = analytic_tree(spacing=0.006, seed=0).xyz + CENTRE
    neighbour = analytic_tree(spacing=0.006, seed=1).xyz + CENTRE + [1.5, 0.0, 0.0]
    canopy = np.c_[rng.uniform(-1, 3, (3000, 2)) + CENTRE[:2], np.full(3000, 3.0)]
    return Cloud(np.concatenate([tree, neighbour, canopy])), len(tree)


def test_reference_column_holds_the_sapling_not_its_neighbours():
    scan, n_tree = _scan()
    box = reference_column(scan.xyz, CENTRE, 0.8, 2.5)
    z0 = scan.xyz[:n_tree, 2].min()  # the tree's base is the lowest point of the column
    np.testing.assert_allclose(box, [[1.2, -1.8, z0], [2.8, -0.2, z0 + 2.5]])
    inside = np.all((scan.xyz >= box[0]) & (scan.xyz <= box[1]), axis=1)
    assert inside[:n_tree].all() and not inside[n_tree:].any()
    with pytest.raises(ValueError, match="no reference point"):
        reference_column(scan.xyz, [50.0, 50.0], 0.8, 2.5)


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    """``steps.tls_traits`` run twice on the scan through the real traits stage: (folder, first, second)."""
    from hydra import compose, initialize_config_dir

    from experiments.traits import main as traits_main
    from sapling_jax.pipeline import steps
    from sapling_jax.pipeline.app import CONFIG_DIR
    from sapling_jax.pipeline.run import PlotRun

    d = tmp_path_factory.mktemp("tls")
    scan, _ = _scan()
    write_cloud(d / "tls.ply", scan)
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"plot={d}", "traits.segmentation.down_sample=0.01",
                                                       'stage_overrides.traits=["progress=false"]'])
        run = PlotRun(cfg, d / "run", {"traits": traits_main.run})
        first = steps.tls_traits(run, "s01", d / "tls.ply", CENTRE)
        n_first = len(run.outcomes)
        second = steps.tls_traits(run, "s01", d / "tls.ply", CENTRE)
    return d, run, n_first, first, second


def test_tls_traits_are_those_of_the_sapling_and_measured_once(measured):
    d, run, n_first, (path, key), second = measured
    t = json.loads(path.read_text())
    assert t["height_m"] == pytest.approx(1.15, abs=0.02)  # the canopy at 3 m would make it ~3 m
    assert t["bifurcations_deg3"] == TREE_BIFURCATIONS
    assert [o.status for o in run.outcomes[:n_first]] == ["done", "done"]
    assert [o.status for o in run.outcomes[n_first:]] == ["cached", "cached"]
    assert second == (path, key)
    cut = read_cloud(d / "run" / "map" / "tls_column" / "s01" / "tls.ply")
    assert len(cut) == t["n_points"]


def _compare_cfg(d: Path, **extra):
    from hydra import compose, initialize_config_dir

    from sapling_jax.pipeline.app import CONFIG_DIR

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="compare", overrides=[f"cloud={d / 'tls.ply'}", f"reference={d / 'tls.ply'}",
                                                        f"out={d / 'cmp'}", *FAST])
    OmegaConf.set_struct(cfg, False)
    for k, v in extra.items():
        cfg[k] = v
    return cfg


def test_compare_takes_measured_traits_instead_of_measuring_again(measured, tmp_path):
    from experiments.compare import main as compare_main

    d, _, _, (path, _), _ = measured
    truth = json.loads(path.read_text())
    out = tmp_path / "cmp"
    out.mkdir()
    summary = compare_main.run(_compare_cfg(d, cloud_traits=str(path), reference_traits=str(path)), out)
    for k in ("height_m", "bifurcations_deg3", "n_points", "lwr"):
        assert summary["traits"][k] == {"cloud": truth[k], "reference": truth[k]}
    assert summary["traits_source"] == {"cloud": str(path), "reference": str(path)}
    assert not (out / "cloud").exists() and not (out / "reference").exists()  # nothing measured here
    assert summary["fscore@0.01"] == 1.0  # the geometry is still compared (a cloud against itself)

    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"height_m": 1.0}))
    with pytest.raises(InputError, match="not a traits.json record") as err:
        compare_main.run(_compare_cfg(d, cloud_traits=str(bad)), out)
    assert str(bad) in str(err.value)


def test_sapling_centre_is_its_first_sessions_dome():
    from sapling_jax.pipeline.run import sapling_centres

    domes = [{"sapling_id": "s01", "session": "2026-08", "t_start_ns": 5, "centre_M": [1.1, 0.0, 0.0]},
             {"sapling_id": "s02", "session": "2026-07", "t_start_ns": 9, "centre_M": [9.0, 9.0, 0.0]},
             {"sapling_id": "s01", "session": "2026-07", "t_start_ns": 7, "centre_M": [1.0, 0.0, 0.0]}]
    assert sapling_centres(domes) == {"s01": [1.0, 0.0, 0.0], "s02": [9.0, 9.0, 0.0]}
