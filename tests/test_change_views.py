"""Change with the sessions' cameras and on noisy clouds: a branch the after cameras do not see is *not observed*,
not lost; one they see is still lost; the frustum test against analytic projections; the ground's skeleton is
never a change."""

from __future__ import annotations

import numpy as np
import pytest
from test_change import sessions  # noqa: F401  (the module-scoped pair of analytic sessions)

from sapling_jax.io import CameraModel, Frames
from sapling_jax.traits.change import (
    GROUND,
    SAPLING,
    ChangeParams,
    SessionTraits,
    branch_changes,
    detect_change,
    sapling_nodes,
    views_seeing,
)
from sapling_jax.traits.topology import TreeGraph


def ring_views(height: float, fy: float, n: int = 8, radius: float = 1.5, h_px: int = 100) -> Frames:
    """``n`` OpenCV cameras on a horizontal ring about the z axis at ``height``, looking at the axis; ``fy`` sets the
    vertical field of view (half-angle ``atan(h_px / 2 / fy)``)."""
    cams, poses = [], []
    for a in np.linspace(0, 2 * np.pi, n, endpoint=False):
        c = np.array([radius * np.cos(a), radius * np.sin(a), height])
        z = -c * np.array([1, 1, 0]) / radius  # forward, horizontal
        x = np.cross(z, [0, 0, 1.0])  # right
        T = np.eye(4)
        T[:3, :3] = np.c_[x, np.cross(z, x), z]  # y down
        T[:3, 3] = c
        poses.append(T)
        cams.append(CameraModel(800, h_px, 400.0, fy, 400.0, h_px / 2))
    return Frames([f"{i}.png" for i in range(n)], cams, np.asarray(poses))


def test_views_seeing_matches_projection():
    f = ring_views(0.2, 400.0, n=1)  # at (1.5, 0, 0.2), looking along -x; half-FOV atan(50/400) = 7.1° vertically
    pts = np.array([[0.0, 0.0, 0.2],  # straight ahead
                    [0.0, 0.0, 0.2 + 1.5 * 0.12],  # 6.8° up: inside
                    [0.0, 0.0, 0.2 + 1.5 * 0.13],  # 7.4° up: outside
                    [3.0, 0.0, 0.2],  # behind
                    [-6.0, 0.0, 0.2]])  # ahead but beyond view_max_range_m
    np.testing.assert_array_equal(views_seeing(pts, f, 5.0), [1, 1, 0, 0, 0])
    offset = np.array([10.0, -2.0, 0.5])  # the same camera stored re-centred (frame = local + offset)
    local = f.T_frame_cam.copy()
    local[:, :3, 3] -= offset
    np.testing.assert_array_equal(views_seeing(pts, Frames(f.image_paths, f.cameras, local, offset=offset), 5.0),
                                  [1, 1, 0, 0, 0])


def test_lost_branch_outside_after_views_is_not_observed(sessions):  # noqa: F811
    before, after, lost, _, tb, ta = sessions
    a, b = np.asarray(lost[0], float), np.asarray(lost[1], float)
    low = ring_views(0.2, 400.0)  # sees z within ~0.2 ± 0.19 m of the stem: not the branch at 0.55-0.75 m
    assert views_seeing(np.array([a, b, (a + b) / 2]), low, 5.0).max() == 0
    ch = detect_change(before.xyz, tb, after.xyz, ta, ChangeParams(), before.labels, after.labels, after_views=low)
    assert ch.lost == [] and len(ch.lost_not_observed) == 1
    assert np.linalg.norm(ch.lost_not_observed[0].centroid_xyz - (a + b) / 2) < 0.06
    assert ch.summary()["n_lost_not_observed"] == 1 and ch.summary()["after_views"] is True

    wide = ring_views(0.4, 60.0, h_px=120)  # half-FOV 45°: the whole sapling
    ch = detect_change(before.xyz, tb, after.xyz, ta, ChangeParams(), before.labels, after.labels, after_views=wide,
                       before_views=wide)
    assert len(ch.lost) == 1 and ch.lost_not_observed == [] and ch.new == []
    assert np.linalg.norm(ch.lost[0].centroid_xyz - (a + b) / 2) < 0.06


def test_ground_skeleton_is_not_the_sapling():
    # a stem from the ground to 0.6 m, a lateral at 0.3 m, and a "root" wandering over the ground (z = 0.02)
    stem = np.c_[np.zeros(7), np.zeros(7), np.linspace(0, 0.6, 7)]
    ground = np.c_[np.linspace(0.05, 0.4, 8), np.zeros(8), np.full(8, 0.02)]
    lateral = np.c_[np.zeros(3), np.linspace(0.05, 0.15, 3), np.full(3, 0.35)]
    nodes = np.vstack([stem, ground, lateral])
    parent = np.r_[-1, np.arange(6), 0, np.arange(7, 14), 3, 15, 16]
    tree = TreeGraph(nodes, parent, 0)
    on = sapling_nodes(tree, 0.0, stem[:3], 0.09) == SAPLING
    np.testing.assert_array_equal(on, np.r_[False, True, True, True, True, True, True, np.zeros(8, bool),
                                            True, True, True])
    flat = sapling_nodes(tree, 0.0, stem[:3], 0.09, component=False)
    np.testing.assert_array_equal(flat, np.where(nodes[:, 2] >= 0.09, SAPLING, GROUND))


@pytest.mark.parametrize("bad", [{"min_views": 0}, {"min_observed_fraction": 0.0}, {"noise_factor": -1.0},
                                 {"ground_clear_m": -0.1}])
def test_bad_view_and_noise_settings_raise(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        ChangeParams(**bad)


def test_noisy_resample_is_not_change(sessions):  # noqa: F811
    """A NeRF-like copy of the before cloud (Gaussian, 1.5 cm a coordinate) is the same sapling: no lost or new
    part at the pair's noise level; three spacings (the truth-cloud cover distance) call much of it lost."""
    before, _, _, _, tb, _ = sessions
    noisy = before.xyz + np.random.default_rng(3).normal(0.0, 0.015, before.xyz.shape)
    ch = detect_change(before.xyz, tb, noisy, tb, ChangeParams(), before.labels, before.labels)
    assert ch.lost == [] and ch.new == []
    tight = detect_change(before.xyz, tb, noisy, tb, ChangeParams(noise_factor=0.0), before.labels, before.labels)
    assert len(tight.lost) + len(tight.new) > 0


def test_part_off_the_other_skeleton_is_unanchored(sessions):  # noqa: F811
    """A lost part must leave the tree both sessions hold: with the after skeleton as anchor the lost lateral is
    found; with an anchor 0.5 m away from every node (clutter beyond the crown) it is dropped and counted."""
    before, after, lost, shift, tb, ta = sessions
    tb, ta, p = SessionTraits.from_traits(tb), SessionTraits.from_traits(ta), ChangeParams()
    after_in_B = after.xyz - shift  # the fixture's known registration
    wood = tb.wood_points(before.xyz)
    kept = branch_changes(tb.tree, wood, after_in_B, np.eye(4), p, anchor=ta.tree.nodes - shift)
    assert len(kept.found) == 1 and kept.n_unanchored == 0
    a, b = np.asarray(lost[0], float), np.asarray(lost[1], float)
    assert np.linalg.norm(kept.found[0].centroid_xyz - (a + b) / 2) < 0.06
    far = branch_changes(tb.tree, wood, after_in_B, np.eye(4), p, anchor=np.array([[2.0, 2.0, 0.5]]))
    assert far.found == [] and far.n_unanchored == 1
