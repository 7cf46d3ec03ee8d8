"""Change between two sessions of an analytic sapling and of a generated one (summer → late summer, a first-order
branch broken off, the neighbours' leaves kept around it): a removed branch is found where it was; a resampled cloud
changes nothing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from scipy.spatial import cKDTree
from test_traits import TREE, analytic_tree

from experiments.traits import read_traits, write_traits
from sapling_jax.io import Cloud, InputError
from sapling_jax.synth.mesh import sample_surface
from sapling_jax.synth.sapling import SaplingSpec, graph_in_W, grow_sapling, sapling_mesh, season_variant
from sapling_jax.traits.change import ChangeParams, SessionTraits, detect_change, kde_distance
from sapling_jax.traits.measure import measure_traits

CFG = {"accurate": {"prune_length_m": 0.03}, "segmentation": {"down_sample": 0.008}}


def with_ground(cloud: Cloud, seed: int) -> Cloud:
    """Add a ground disc (label 2, radius 0.3 m) at z = 0 so the registration is well posed."""
    rng = np.random.default_rng(seed)
    r, t = 0.3 * np.sqrt(rng.uniform(0, 1, 1500)), rng.uniform(0, 2 * np.pi, 1500)
    ground = np.c_[r * np.cos(t), r * np.sin(t), np.zeros(1500)]
    return Cloud(np.vstack([cloud.xyz, ground]), labels=np.r_[cloud.labels, np.full(1500, 2, np.int32)])


@pytest.fixture(scope="module")
def sessions():
    before = with_ground(analytic_tree(spacing=0.006, seed=0), 0)
    lost = TREE[2]  # the lateral from (0, 0, 0.55) to (-0.1, 0.27, 0.75)
    after = with_ground(analytic_tree(spacing=0.006, seed=1, tree=[s for s in TREE if s is not lost]), 1)
    shift = np.array([0.012, -0.008, 0.006])
    after = Cloud(after.xyz + shift, labels=after.labels)
    return before, after, lost, shift, measure_traits(before, CFG), measure_traits(after, CFG)


def test_registration_recovers_shift_on_stable_parts(sessions):
    before, after, _, shift, tb, ta = sessions
    ch = detect_change(before.xyz, tb, after.xyz, ta, ChangeParams(), before.labels, after.labels)
    np.testing.assert_allclose(ch.T_B_A[:3, 3], -shift, atol=0.003)
    assert np.median(ch.d_after_to_before) < 0.005  # the unchanged parts coincide after registration


def test_lost_branch_detected_and_located(sessions):
    before, after, lost, _, tb, ta = sessions
    ch = detect_change(before.xyz, tb, after.xyz, ta, ChangeParams(), before.labels, after.labels)
    assert len(ch.lost) == 1 and len(ch.new) == 0
    a, b = np.asarray(lost[0], float), np.asarray(lost[1], float)
    found = ch.lost[0]
    assert np.linalg.norm(found.base_xyz - a) < 0.05  # where the branch left the stem
    assert np.linalg.norm(found.break_xyz - a) < 0.04  # where its wood met the stem's
    assert np.linalg.norm(found.centroid_xyz - (a + b) / 2) < 0.06
    assert found.length_m == pytest.approx(np.linalg.norm(b - a), rel=0.3)
    assert ch.summary()["n_lost_branches"] == 1
    assert kde_distance(tb, tb) == 0.0
    assert 0.0 <= ch.kde_js <= 1.0


def test_no_change_pair_reports_no_broken_branch(sessions):
    """The same tree sampled twice (another noise seed, shifted): nothing lost, nothing new."""
    before, _, _, _, tb, _ = sessions
    again = with_ground(analytic_tree(spacing=0.006, seed=2), 2)
    again = Cloud(again.xyz + np.array([-0.007, 0.01, 0.004]), labels=again.labels)
    ta = measure_traits(again, CFG)
    ch = detect_change(before.xyz, tb, again.xyz, ta, ChangeParams(), before.labels, again.labels)
    assert ch.lost == [] and ch.new == []
    back = detect_change(again.xyz, ta, before.xyz, tb, ChangeParams(), again.labels, before.labels)
    assert back.lost == [] and back.new == []


def test_precomputed_traits_read_back_give_the_same_change(sessions, tmp_path):
    """The traits stage's files (traits.json + skeleton with its parent field) stand in for re-measuring."""
    before, after, lost, _, tb, ta = sessions
    write_traits(tmp_path / "b", before, tb)
    write_traits(tmp_path / "a", after, ta)
    rb, ra = read_traits(tmp_path / "b", len(before)), read_traits(tmp_path / "a", len(after))
    fresh = SessionTraits.from_traits(tb)
    np.testing.assert_array_equal(rb.tree.parent, fresh.tree.parent)
    np.testing.assert_allclose(rb.tree.nodes, fresh.tree.nodes, atol=1e-12)
    np.testing.assert_array_equal(rb.wood, fresh.wood)
    np.testing.assert_array_equal(ra.wood, SessionTraits.from_traits(ta).wood)
    ch = detect_change(before.xyz, rb, after.xyz, ra, ChangeParams(), before.labels, after.labels)
    assert len(ch.lost) == 1 and len(ch.new) == 0
    assert np.linalg.norm(ch.lost[0].base_xyz - np.asarray(lost[0], float)) < 0.05
    assert ch.deltas["delta_bifurcations_deg3"] == ta.accurate.bifurcations.deg3 - tb.accurate.bifurcations.deg3
    assert kde_distance(rb, ra) == pytest.approx(kde_distance(tb, ta), abs=1e-9)
    with pytest.raises(InputError, match="not the traits of this cloud"):
        read_traits(tmp_path / "b", len(before) + 1)
    classes = next((tmp_path / "a").glob("point-classes-*.npy"))
    np.save(classes, np.zeros(len(after) - 1, np.int8))
    with pytest.raises(InputError, match=f"not {len(after)} point classes"):
        read_traits(tmp_path / "a", len(after))
    classes.unlink()
    assert read_traits(tmp_path / "a", len(after)).wood is None  # traits written before the classes existed
    (tmp_path / "b" / "traits.json").write_text("{}")
    with pytest.raises(InputError, match="no height_m"):
        read_traits(tmp_path / "b")


def test_translation_only_icp_recovers_a_known_shift_and_rotation_angle():
    from sapling_jax.traits.change import rotation_deg, translation_icp

    rng = np.random.default_rng(3)
    target = np.c_[rng.uniform(-0.3, 0.3, (2000, 2)), np.zeros(2000)]  # ground disc ...
    target = np.vstack([target, np.c_[0.012 * np.cos(t := rng.uniform(0, 6.3, 800)), 0.012 * np.sin(t),
                                      rng.uniform(0, 0.5, 800)]])  # ... and a stem
    shift = np.array([0.01, -0.015, 0.007])
    np.testing.assert_allclose(translation_icp(target + shift, target, 0.05, 50), -shift, atol=0.002)
    c, s = np.cos(np.radians(7.0)), np.sin(np.radians(7.0))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    assert rotation_deg(T) == pytest.approx(7.0)


def test_wood_mask_must_belong_to_the_cloud(sessions):
    before, _, _, _, tb, _ = sessions
    st = SessionTraits.from_traits(tb)
    assert st.wood is not None and len(st.wood_points(before.xyz)) == int(st.wood.sum())
    with pytest.raises(ValueError, match="wood mask"):
        st.wood_points(before.xyz[:-1])


# ---------------------------------------------------------------- generated sapling, summer -> late summer

REPO = Path(__file__).resolve().parents[1]
WOOD_MODEL = "traits/wood@traits.leaf.model=mixed_flow_extent"


def surface(sapling, seed: int) -> Cloud:
    mesh = sapling_mesh(sapling, 1, np.random.default_rng(seed))
    xyz, _, face = sample_surface(mesh, 25_000.0, np.random.default_rng(seed + 1))
    return Cloud(xyz, labels=mesh.labels[face].astype(np.int32))


@pytest.fixture(scope="module")
def broken():
    """A 0.8 m broadleaf in summer, resampled in summer, and in late summer (7 % of the leaves dropped, the first-order
    branch ``_branch_to_break`` picks gone past its stub) with the project's traits config; the truth break point
    (the stub's end) and the summer graph nodes that are gone."""
    # the wood model pinned (the one the cover thresholds were measured with) so a change of the default is not
    # mistaken for a change of the sapling
    with initialize_config_dir(str(REPO / "configs"), version_base=None):
        cfg = OmegaConf.to_container(compose("traits", overrides=["cloud=none", WOOD_MODEL]).traits, resolve=True)
    cfg["ground_z"] = 0.0
    s = grow_sapling("s", SaplingSpec(height_m=0.8), np.zeros(3), np.random.default_rng(3))
    summer, late = season_variant(s, "summer"), season_variant(s, "late_summer")
    clouds = [surface(summer, 10), surface(late, 20), surface(summer, 30)]
    g_summer, g_late = graph_in_W(summer)["nodes_xyz"], graph_in_W(late)["nodes_xyz"]  # the mesh's frame
    d, _ = cKDTree(g_late).query(g_summer)
    gone = g_summer[d > 1e-9]
    d_stub, i_stub = cKDTree(g_late).query(gone)
    return clouds, [measure_traits(c, cfg) for c in clouds], g_late[i_stub[np.argmin(d_stub)]], gone


def test_broken_branch_hidden_by_leaves_is_found_at_its_stub(broken):
    (before, after, _), (tb, ta, _), break_xyz, gone = broken
    # the hard case: the late-summer cloud (neighbouring leaves) still comes within 3 cm of the lost branch
    assert np.median(cKDTree(after.xyz).query(gone)[0]) < 0.03
    ch = detect_change(before.xyz, tb, after.xyz, ta, ChangeParams(), before.labels, after.labels)
    assert len(ch.lost) >= 1 and ch.new == []
    for part in ch.lost:  # every lost part lies on the broken branch and broke off at its stub
        assert np.min(np.linalg.norm(gone - part.centroid_xyz, axis=1)) < 0.05
        assert np.linalg.norm(part.break_xyz - break_xyz) < 0.03
    assert sum(p.length_m for p in ch.lost) > 0.5 * np.linalg.norm(np.ptp(gone, axis=0))


def test_resampled_generated_sapling_loses_and_gains_nothing(broken):
    (before, _, again), (tb, _, tc), _, _ = broken
    for x, tx, y, ty in ((before, tb, again, tc), (again, tc, before, tb)):
        ch = detect_change(x.xyz, tx, y.xyz, ty, ChangeParams(), x.labels, y.labels)
        assert ch.lost == [] and ch.new == []
        np.testing.assert_allclose(ch.T_B_A, np.eye(4), atol=2e-3)  # one frame: the shared bole agrees


@pytest.mark.parametrize("bad", [{"min_uncovered_fraction": 0.0}, {"min_uncovered_fraction": 1.5},
                                 {"cover_radius_m": 0.0}, {"min_branch_m": -0.01}, {"min_wood_points": 0}])
def test_change_settings_out_of_range_are_refused(bad):
    with pytest.raises(ValueError, match=f"change.{next(iter(bad))}"):
        ChangeParams(**bad)
