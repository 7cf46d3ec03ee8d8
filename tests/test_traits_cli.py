"""``sapling-jax traits|change|compare`` end to end on small analytic clouds: products, keys, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from test_traits import TREE, TREE_BIFURCATIONS, analytic_tree

from sapling_jax.io import Cloud, read_cloud, write_cloud

REPO = Path(__file__).resolve().parents[1]
FAST = ["traits.segmentation.down_sample=0.01", "progress=false"]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sapling_jax.cli", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def clouds(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("clouds")
    write_cloud(d / "before.ply", analytic_tree(spacing=0.006, seed=0))
    write_cloud(d / "after.ply", analytic_tree(spacing=0.006, seed=1, tree=[s for s in TREE if s is not TREE[2]]))
    return d


def test_traits_cli_writes_the_paper_pipeline_files(clouds, tmp_path):
    r = run("traits", f"cloud={clouds / 'before.ply'}", f"out={tmp_path}", "name=s01", *FAST)
    assert r.returncode == 0, r.stderr
    t = json.loads((tmp_path / "traits.json").read_text())
    for key in ("height_m", "height_method", "bifurcations_deg3", "bifurcations_sum", "n_leaf", "n_wood", "lwr",
                "leaf_radius_m", "n_points", "profile"):
        assert key in t
    assert t["bifurcations_deg3"] == TREE_BIFURCATIONS
    assert t["height_m"] == pytest.approx(1.15, abs=0.02)
    for f in ("skeleton-s01.pcd", "leaf-nodes-s01.pcd", "leaf-density-kde-s01.png", "traits-s01.png"):
        assert (tmp_path / f).stat().st_size > 0
    leaf, rest = read_cloud(tmp_path / "leaf-region-s01.pcd"), read_cloud(tmp_path / "rest-region-s01.pcd")
    assert (len(leaf), len(rest)) == (t["n_leaf"], t["n_wood"])
    lines = o3d.io.read_line_set(str(tmp_path / "topology-s01.ply"))  # vertex + edge (vertex1, vertex2)
    assert len(lines.lines) == len(lines.points) - 1  # a tree
    header = (tmp_path / "topology-s01.ply").read_bytes()[:400].decode("ascii", "replace")
    assert "element edge" in header and "vertex1" in header and "vertex2" in header


def test_traits_cli_bad_input_is_one_line_and_exit_2(tmp_path):
    plane = tmp_path / "plane.ply"  # a horizontal plane: no sapling to measure
    write_cloud(plane, Cloud(np.c_[np.random.default_rng(0).uniform(0, 1, (300, 2)), np.ones(300)]))
    r = run("traits", f"cloud={plane}", f"out={tmp_path / 'out'}", *FAST)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and str(plane) in r.stderr and "horizontal plane" in r.stderr


def test_change_and_compare_cli(clouds, tmp_path):
    # the traits stage's folder reused for the before cloud, the after cloud measured by change itself
    r = run("traits", f"cloud={clouds / 'before.ply'}", f"out={tmp_path / 'before'}", "name=before", *FAST)
    assert r.returncode == 0, r.stderr
    r = run("change", f"before={clouds / 'before.ply'}", f"after={clouds / 'after.ply'}", f"out={tmp_path / 'c'}",
            f"before_traits={tmp_path / 'before'}", *FAST)
    assert r.returncode == 0, r.stderr
    c = json.loads((tmp_path / "c" / "change.json").read_text())
    assert c["traits_source"] == {"before": str(tmp_path / "before"), "after": "measured"}
    assert c["n_lost_branches"] == 1 and c["n_new_branches"] == 0
    assert np.linalg.norm(np.subtract(c["lost_branches"][0]["base_xyz"], TREE[2][0])) < 0.05  # where it left the stem
    assert (tmp_path / "c" / "change-before-after.png").stat().st_size > 0
    r = run("change", f"before={clouds / 'after.ply'}", f"after={clouds / 'after.ply'}", f"out={tmp_path / 'x'}",
            f"before_traits={tmp_path / 'before'}", *FAST)  # traits of another cloud
    assert r.returncode == 2 and "not the traits of this cloud" in r.stderr and r.stderr.strip().count("\n") == 0
    r = run("compare", f"cloud={clouds / 'after.ply'}", f"reference={clouds / 'before.ply'}", f"out={tmp_path / 'k'}",
            "traits_enabled=false", "box=[[-0.5,-0.5,-0.1],[0.5,0.5,1.5]]")
    assert r.returncode == 0, r.stderr
    k = json.loads((tmp_path / "k" / "compare.json").read_text())
    for t in ("0.01", "0.02", "0.05", "0.1"):
        assert 0.0 <= k[f"fscore@{t}"] <= 1.0
    assert k["precision@0.02"] > 0.99  # every after point lies on the before surface
    area = np.array([2 * np.pi * r * np.linalg.norm(np.subtract(b, a)) for a, b, r in TREE])
    missing = area[2] / area.sum()  # the lost branch's share of the before surface
    assert k["recall@0.02"] == pytest.approx(1 - missing, abs=0.03)
