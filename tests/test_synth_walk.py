"""The dome walk frames the whole sapling: every front-camera dome view holds its stem base and crown top."""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.synth.camera import distort, make_rig, pixel_rays
from sapling_jax.synth.plot import ground_z, make_plot
from sapling_jax.synth.sapling import SaplingSpec, grow_sapling, sapling_mesh
from sapling_jax.synth.walk import _Aim, dome_pitch, fit_radius, plan_walk, sapling_elevations
from sapling_jax.synth.world import load_preset


def _dome_views(preset: str, heights: list[float]):
    """True saplings of ``heights`` on the preset's plot, the walk around them, and the cam0 dome captures."""
    cfg = load_preset(preset)
    plot = make_plot(dict(cfg["plot"], n_saplings=len(heights)), np.random.default_rng(3))
    meshes = []
    for k, h in enumerate(heights):
        base = np.array([*plot.sapling_xy[k], float(ground_z(plot.terrain, plot.sapling_xy[k]))])
        s = grow_sapling(f"s{k}", SaplingSpec(height_m=h), base, np.random.default_rng(k))
        meshes.append((base, sapling_mesh(s, k + 1, np.random.default_rng(k)).vertices))
    true_h = np.array([v[:, 2].max() - b[2] for b, v in meshes])  # the traits' height: mesh top above the base
    walk = plan_walk(plot, true_h, cfg["walk"], 0, np.random.default_rng(5))
    rig = make_rig(cfg["camera"]["width"], cfg["camera"]["height"], cfg["camera"]["hfov_deg"])
    step = round(cfg["walk"]["rate_hz"] / cfg["camera"]["dome_hz"])
    cap = (walk.in_dome >= 0) & (np.arange(len(walk.t_ns)) % step == 0)
    return cfg, meshes, walk, rig, cap


def _pixels(cam, T_W_cam: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pc = (X - T_W_cam[:3, 3]) @ T_W_cam[:3, :3]
    uv = distort(cam, pc[:, :2] / pc[:, 2:3]) * [cam.fx, cam.fy] + [cam.cx, cam.cy]
    return uv, pc[:, 2]


@pytest.mark.parametrize("preset,heights", [("demo", [0.8, 1.4]), ("plot", [0.55, 2.6])])
def test_every_dome_view_holds_stem_base_and_crown_top(preset, heights):
    cfg, meshes, walk, rig, cap = _dome_views(preset, heights)
    cam, T_base_cam = rig.cameras["cam0"], rig.T_base_cam["cam0"]
    for k, (base, verts) in enumerate(meshes):
        top = verts[np.argmax(verts[:, 2])]
        views = np.flatnonzero(cap & (walk.in_dome == k))
        assert len(views) >= 20
        in_frame = []
        for i in views:
            uv, z = _pixels(cam, walk.T_W_base[i] @ T_base_cam, np.stack([base, top]))
            assert np.all(z > 0)
            assert np.all((uv >= 0) & (uv <= [cam.width, cam.height])), (preset, k, i, uv)
            uv, z = _pixels(cam, walk.T_W_base[i] @ T_base_cam, verts[::7])
            in_frame.append(np.mean((z > 0) & np.all((uv >= 0) & (uv <= [cam.width, cam.height]), axis=1)))
        # the whole plant, not just its two ends: the crown's sides fit the 90° width too
        assert np.min(in_frame) > 0.99, (preset, k, np.min(in_frame))


def test_old_single_target_aim_lost_the_top_of_the_tall_sapling():
    """The ground truth the test above guards: one look-at point at 0.45·H from the ring's
    centre-line puts a 1.4 m crown's top above the image (vertical half-FOV 36.9°) from the lowest ring."""
    cfg = load_preset("demo")
    cam = make_rig(cfg["camera"]["width"], cfg["camera"]["height"], cfg["camera"]["hfov_deg"]).cameras["cam0"]
    half = np.arctan2(cam.cy, cam.fy)
    h, d, z_cam = 1.4, 1.0 * 1.4**0.5 - 0.12, max(-0.3 + 0.7, 0.3)
    old_pitch = np.arctan2(0.45 * h - z_cam, d)
    _, eps_top = sapling_elevations(d, z_cam, h, 0.2 * h)
    assert eps_top - old_pitch > half
    aim = _Aim(1.1 * h, 0.25 * h, half - np.deg2rad(4.0), 0.12)
    r = fit_radius(1.0 * 1.4**0.5, z_cam, aim)
    assert eps_top - dome_pitch(r - 0.12, z_cam, aim) < half


def test_pitch_centres_the_extent_or_keeps_the_top():
    aim = _Aim(top=1.5, crown=0.3, half=np.deg2rad(30.0), ahead=0.0)
    # fits: base and top equally far from the view axis
    d, z = 3.0, 0.8
    eps_b, eps_t = np.arctan2(-0.8, 3.0), np.arctan2(0.7, 2.7)
    psi = dome_pitch(d, z, aim)
    assert psi - eps_b == pytest.approx(eps_t - psi)
    assert eps_t - eps_b < 2 * aim.half
    # looked down on: the top's far edge is the highest point of it in view
    assert sapling_elevations(3.0, 2.0, 1.5, 0.3)[1] == pytest.approx(np.arctan2(-0.5, 3.3))
    # too close to fit: the top sits α below the upper edge, the base is out
    d, z = 1.0, 0.3
    eps_b, eps_t = np.arctan2(-0.3, 1.0), np.arctan2(1.2, 0.7)
    assert eps_t - eps_b > 2 * aim.half
    assert dome_pitch(d, z, aim) == pytest.approx(eps_t - aim.half)


def test_fit_radius_is_the_nearest_ring_that_fits():
    aim = _Aim(top=2.86, crown=0.65, half=np.deg2rad(32.87), ahead=0.12)
    assert fit_radius(5.0, 1.0, aim) == 5.0  # far enough already
    r = fit_radius(1.6, 1.0, aim)
    assert r > 1.6
    eps_b, eps_t = sapling_elevations(r - aim.ahead, 1.0, aim.top, aim.crown)
    assert eps_t - eps_b == pytest.approx(2 * aim.half, abs=1e-6)
    eps_b, eps_t = sapling_elevations(r - 0.01 - aim.ahead, 1.0, aim.top, aim.crown)
    assert eps_t - eps_b > 2 * aim.half


@pytest.mark.parametrize("preset", ["tiny", "demo", "plot"])
def test_aim_keys_match_the_rig(preset):
    cfg = load_preset(preset)
    w = cfg["walk"]
    rig = make_rig(cfg["camera"]["width"], cfg["camera"]["height"], cfg["camera"]["hfov_deg"])
    cam = rig.cameras["cam0"]
    # the narrower of the two vertical half-angles the rendered image actually spans (pixel edges, distortion)
    rays = pixel_rays(cam, np.array([[cam.cx, 0.0], [cam.cx, float(cam.height)]]))
    half = np.degrees(np.min(np.abs(np.arctan(rays[:, 1]))))
    assert w["dome_view_half_deg"] <= half + 0.05
    assert w["dome_camera_ahead_m"] == pytest.approx(rig.T_base_cam["cam0"][0, 3])
    assert 0 < w["dome_aim_margin_deg"] < w["dome_view_half_deg"]


@pytest.mark.parametrize("preset", ["demo", "plot"])
def test_view_tilts_smoothly(preset):
    """No pitch jump anywhere: stepping into a dome, between rings, and out (the old aim swung the view by
    up to 330°/s where the operator turned from the sapling to the row)."""
    cfg = load_preset(preset)
    heights = np.array(cfg["saplings"]["heights_m"])
    plot = make_plot(dict(cfg["plot"], n_saplings=len(heights)), np.random.default_rng(0))
    walk = plan_walk(plot, heights, cfg["walk"], 0, np.random.default_rng(1))
    psi = np.degrees(np.arcsin(walk.T_W_base[:, 2, 0]))
    rate = np.abs(np.diff(psi)) * cfg["walk"]["rate_hz"]
    # planned tilt rate plus the hand shake's (three 0.6° sinusoids up to 1.2 Hz: ≤ 13.6°/s)
    assert rate.max() < cfg["walk"]["pitch_rate_deg_s"] + 13.6
