"""Sapling generator: ground-truth traits recomputed independently from the written mesh, graph and cloud."""

from __future__ import annotations

import json
from pathlib import Path

import networkx as nx
import numpy as np
import open3d as o3d
import pytest
from test_synth_ply import read_mesh_face_labels

from sapling_jax.io import read_cloud
from sapling_jax.synth.mesh import LEAF, WOOD
from sapling_jax.synth.sapling import SEASONS, SaplingSpec, grow_sapling, sapling_mesh, season_variant


def _sapling_dirs(world: Path):
    w = json.loads((world / "ground_truth" / "world.json").read_text())
    for s in w["saplings"]:
        for season in s["traits"]:
            yield s, season, world / "ground_truth" / "saplings" / s["id"] / season


def test_height_bifurcations_lwr_recomputed_from_files(tiny_world):
    seen = 0
    for s, _season, d in _sapling_dirs(tiny_world):
        traits = json.loads((d / "traits.json").read_text())
        mesh = o3d.io.read_triangle_mesh(str(d / "mesh.ply"))
        z_top = np.asarray(mesh.vertices)[:, 2].max()
        assert traits["height_m"] == pytest.approx(z_top - s["position_W"][2], abs=1e-5)
        assert 0.5 <= traits["height_m"] <= 3.0
        g = json.loads((d / "graph.json").read_text())
        G = nx.Graph()
        G.add_edges_from(map(tuple, g["edges"]))
        assert nx.is_tree(G)
        deg = np.array([d_ for _, d_ in G.degree()])
        assert traits["bifurcations_deg3"] == int((deg >= 3).sum())
        assert traits["bifurcations_sum"] == int((deg[deg >= 3] - 2).sum())
        # a tree's branchings and tips are tied: Σ(deg − 2) over branch nodes = (degree-1 nodes) − 2
        assert traits["bifurcations_sum"] == int((deg == 1).sum()) - 2
        cloud = read_cloud(d / "cloud.ply")
        n_leaf, n_wood = int((cloud.labels == LEAF).sum()), int((cloud.labels == WOOD).sum())
        assert (traits["n_leaf"], traits["n_wood"], traits["n_points"]) == (n_leaf, n_wood, len(cloud))
        assert traits["lwr"] == pytest.approx(n_leaf / n_wood)
        seen += 1
    assert seen >= 2


def test_cloud_labels_follow_mesh_area_and_lie_on_the_mesh(tiny_world):
    for _, _, d in _sapling_dirs(tiny_world):
        v, f, lab = read_mesh_face_labels(d / "mesh.ply")
        area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
        cloud = read_cloud(d / "cloud.ply")
        leaf_share_area = area[lab == LEAF].sum() / area.sum()
        leaf_share_pts = (cloud.labels == LEAF).mean()
        # area-uniform sampling (minus the few cm of stem below ground): shares agree to a few %
        assert leaf_share_pts == pytest.approx(leaf_share_area, abs=0.03)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(v.astype(np.float32), f.astype(np.uint32))
        closest = scene.compute_closest_points(cloud.xyz.astype(np.float32))
        dist = np.linalg.norm(closest["points"].numpy() - cloud.xyz, axis=1)
        assert dist.max() < 1e-5
        # each point's label is the label of the face it lies on (ties only at leaf/twig junctions)
        assert np.mean(lab[closest["primitive_ids"].numpy()] == cloud.labels) > 0.99


@pytest.mark.parametrize("species,height", [("broadleaf", 0.6), ("broadleaf", 2.5), ("conifer", 1.5)])
def test_generator_is_plausible(species, height):
    spec = SaplingSpec(height_m=height, species=species)
    s = grow_sapling("x", spec, np.zeros(3), np.random.default_rng(3))
    mesh = sapling_mesh(s, 1, np.random.default_rng(4))
    top = mesh.vertices[:, 2].max()
    assert 0.8 * height <= top <= 1.25 * height
    deg = s.graph.degree()
    tips = (deg == 1) & (s.graph.parent >= 0)
    # pipe model: the stem gets ~1.5 cm unless a small sapling has too few tips (exponent capped at 1.6)
    assert 0.005 <= s.graph.radius[0] <= 0.015 * 1.001
    if height >= 1.0:
        assert s.graph.radius[0] == pytest.approx(0.015, rel=0.01)
    assert np.all((s.graph.radius[tips] >= 0.001) & (s.graph.radius[tips] <= 0.002))
    assert np.all(np.diff(s.graph.radius[s.graph.edges], axis=1) <= 1e-12)  # radii never grow outward
    if species == "conifer":
        assert (deg >= 5).any()  # whorls: several laterals at one node
    assert len(s.leaves) > 50


def test_seasons_are_nested_and_lose_a_branch():
    s = grow_sapling("x", SaplingSpec(height_m=1.2), np.zeros(3), np.random.default_rng(0))
    summer = season_variant(s, "summer")
    late = season_variant(s, "late_summer")
    winter = season_variant(s, "winter")
    assert len(summer.graph) == len(s.graph) and late.broken_axis is not None
    assert len(late.graph) < len(summer.graph) and len(late.leaves) < len(summer.leaves)
    assert len(winter.leaves) == 0 and SEASONS["winter"].leaf_keep == 0.0
    # the late-summer skeleton is the summer one minus the broken branch: every node is a summer node
    d = np.linalg.norm(late.graph.xyz[:, None] - summer.graph.xyz[None], axis=-1).min(1)
    assert d.max() == 0.0
    assert (late.graph.degree() >= 3).sum() < (summer.graph.degree() >= 3).sum()
