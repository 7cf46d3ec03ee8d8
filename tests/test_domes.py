"""Dome windows against the synthetic truth (``domes.json``) and analytic walks that must give no dome."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sapling_jax.geometry import make_T, so3_exp
from sapling_jax.io import CameraModel, InputError, RigCalibration, Trajectory, read_session
from sapling_jax.slam.domes import DomeConfig, find_domes


@pytest.mark.parametrize("mode", ["given", "auto"])
def test_tiny_world_domes_match_truth_within_2_s(tiny_world, mode):
    world = json.loads((tiny_world / "ground_truth" / "world.json").read_text())
    truth = json.loads((tiny_world / "ground_truth" / "domes.json").read_text())
    for name, entry in world["sessions"].items():
        s = read_session(tiny_world / "sessions" / name)
        T_M_W = np.asarray(entry["T_M_W"])
        pos = {sp["id"]: T_M_W[:3, :3] @ np.asarray(sp["position_W"]) + T_M_W[:3, 3] for sp in world["saplings"]}
        domes = find_domes(s.trajectory, s.calibration, s.images, pos if mode == "given" else None, session=name)
        mine = [t for t in truth if t["session"] == name]
        assert len(domes) == len(mine)  # every sapling, and no false dome
        for t in mine:
            d = min(domes, key=lambda d: abs(d.t_start_ns - t["t_start_ns"]))
            if mode == "given":
                assert d.sapling_id == t["sapling_id"]
            assert abs(d.t_start_ns - t["t_start_ns"]) <= 2e9 and abs(d.t_end_ns - t["t_end_ns"]) <= 2e9
            # the centre is where the cameras converge: within the sapling's drifted position
            assert np.linalg.norm(d.centre_M[:2] - pos[t["sapling_id"]][:2]) < 0.5
            assert set(d.images) == set(s.images) and all(len(v) > 0 for v in d.images.values())
            print(f"{mode} {name} {t['sapling_id']}: start {(d.t_start_ns - t['t_start_ns']) * 1e-9:+.1f} s, "
                  f"end {(d.t_end_ns - t['t_end_ns']) * 1e-9:+.1f} s, winding {d.winding_deg:.0f}°")


def _walk(points_xy: np.ndarray, look: str, centre=np.zeros(2), speed=0.5, rate=10.0):
    """Poses along ``points_xy`` (dense), base x axis looking along the path, at ``centre`` or away from it."""
    seg = np.linalg.norm(np.diff(points_xy, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    t = np.arange(0, s[-1] / speed, 1 / rate)
    p = np.c_[np.interp(t * speed, s, points_xy[:, 0]), np.interp(t * speed, s, points_xy[:, 1])]
    if look == "path":
        fwd = np.gradient(p, axis=0)
    else:
        fwd = (centre - p) * (1 if look == "in" else -1)
    yaw = np.arctan2(fwd[:, 1], fwd[:, 0])
    T = np.stack([make_T(so3_exp(np.array([0.0, 0.0, a])), np.r_[q, 1.5]) for a, q in zip(yaw, p, strict=True)])
    return Trajectory((t * 1e9).astype(np.int64) + 10**18, T, frame="M")


def _circle(r, turns=2.0, c=np.zeros(2), n=2000):
    a = np.linspace(0, 2 * np.pi * turns, n)
    return c + r * np.c_[np.cos(a), np.sin(a)]


def test_lawnmower_and_outward_circle_are_not_domes():
    rows = [np.c_[np.linspace(0, 30, 300), np.full(300, y)][:: 1 if k % 2 == 0 else -1] for k, y in
            enumerate([0.0, 3.0, 6.0, 9.0])]
    lawn = _walk(np.concatenate(rows), "path", speed=1.0)  # U-turns of radius 1.5 m look along the path
    assert find_domes(lawn, None, None) == []
    outward = _walk(_circle(1.5), "out")
    assert find_domes(outward, None, None) == []
    assert find_domes(outward, None, None, {"s1": np.array([0.0, 0.0, 0.5])}) == []


def test_inward_circle_is_one_dome_with_its_centre_and_window():
    c = np.array([4.0, -2.0])
    path = np.concatenate([np.c_[np.linspace(14.0, 4 + 1.2, 200), np.full(200, -2.0)][:-1],  # radial approach
                           _circle(1.2, turns=2.0, c=c)])
    traj = _walk(path, "in", centre=c)
    walking = np.linalg.norm(traj.positions[:, :2] - c, axis=1) > 1.25
    traj.T[walking, :2, :2] = -np.eye(2)  # looking along the approach (−x) while walking in
    cam = CameraModel(64, 48, 40.0, 40.0, 32.0, 24.0)
    # one camera looking along the base x axis: OpenCV z = base x
    T_base_cam = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]])
    rig = RigCalibration({"cam0": cam}, {"cam0": T_base_cam})
    t_img = traj.t_ns[::5]
    images = {"cam0": (t_img, [f"{t}.jpg" for t in t_img])}
    T_E_M = make_T(np.eye(3), np.array([620_000.0, 5_730_000.0, 100.0]))
    domes = find_domes(traj, rig, images, None, DomeConfig(), T_E_M=T_E_M, session="x")
    assert len(domes) == 1
    d = domes[0]
    assert np.linalg.norm(d.centre_M[:2] - c) < 0.05 and abs(d.winding_deg - 720) < 40
    t_circle = traj.t_ns[~walking]
    assert abs(d.t_start_ns - t_circle[0]) < 1.5e9 and abs(d.t_end_ns - t_circle[-1]) < 1.5e9
    np.testing.assert_allclose(d.centre_E, d.centre_M + T_E_M[:3, 3])
    assert 0 < len(d.images["cam0"]) <= len(t_img)


def test_nan_pose_is_one_clear_error():
    traj = _walk(_circle(1.5), "in")
    traj.T[10, 2, 3] = np.nan
    with pytest.raises(InputError, match="session x trajectory: pose 10 .* not finite"):
        find_domes(traj, None, None, session="x")


def test_domes_stage_writes_json_with_given_saplings(tiny_world, tmp_path):
    from omegaconf import OmegaConf

    from experiments.domes import run

    world = json.loads((tiny_world / "ground_truth" / "world.json").read_text())
    name = next(iter(world["sessions"]))
    T_M_W = np.asarray(world["sessions"][name]["T_M_W"])
    sap = [{"id": sp["id"], "position_M": (T_M_W[:3, :3] @ np.asarray(sp["position_W"]) + T_M_W[:3, 3]).tolist()}
           for sp in world["saplings"]]
    (tmp_path / "saplings.json").write_text(json.dumps(sap))
    cfg = OmegaConf.create({"sessions": [str(tiny_world / "sessions" / name)], "merge": None, "georef_json": None,
                            "saplings": str(tmp_path / "saplings.json"), "out": str(tmp_path / "out"),
                            "domes": OmegaConf.load("configs/slam/domes/default.yaml")})
    run(cfg, tmp_path / "out")
    out = json.loads((tmp_path / "out" / "domes.json").read_text())
    truth = [t for t in json.loads((tiny_world / "ground_truth" / "domes.json").read_text()) if t["session"] == name]
    assert out["n_domes"] == len(truth) and out["mode"] == "given"
    for key in ("sapling_id", "session", "t_start_ns", "t_end_ns", "centre_M", "centre_E", "images"):
        assert key in out["domes"][0]
    assert abs(out["domes"][0]["t_start_ns"] - truth[0]["t_start_ns"]) <= 2e9
    assert (tmp_path / "out" / "domes.png").is_file()
    (tmp_path / "bad.json").write_text('[{"id": "s01"}]')
    cfg.saplings = str(tmp_path / "bad.json")
    with pytest.raises(InputError, match="neither 'position_M' nor 'position_E'"):
        run(cfg, tmp_path / "out2")
    assert not (tmp_path / "out2").exists()


def test_walking_up_past_a_sapling_with_a_side_camera_is_not_part_of_its_dome():
    """The plot preset's tall saplings: the row passes 2.2 m from the sapling with a three-camera rig
    (forward, left, right; the left one looks at the sapling all along), then a step in to a 2 m ring,
    two turns with the forward camera looking in, and back out. The window is the ring (±2 s), not the
    walk up to it (the sweep test alone took 5 s of the row in), and the automatic centre is the
    sapling, not a point near the ring where the side cameras' axes (tangents) meet."""
    c = np.zeros(2)
    row_in = np.c_[np.linspace(-12.0, 0.0, 400), np.full(400, -2.2)]
    step_in = np.c_[np.zeros(20), np.linspace(-2.2, -2.0, 20)]
    ring = _circle(2.0, turns=2.0, c=c)[:, ::-1] * [1, -1]  # starts at (0, −2)
    row_out = np.c_[np.linspace(0.0, 12.0, 400), np.full(400, -2.2)]
    path = np.concatenate([row_in[:-1], step_in[:-1], ring, step_in[::-1][1:], row_out[1:]])
    traj = _walk(path, "in", centre=c)
    on_row = np.abs(traj.positions[:, 1] + 2.2) < 1e-6
    traj.T[on_row, :3, :3] = _walk(path, "path").T[on_row, :3, :3]
    on_ring = np.abs(np.linalg.norm(traj.positions[:, :2] - c, axis=1) - 2.0) < 0.01
    on_ring[: np.flatnonzero(on_ring)[0]] = False
    t_ring = traj.t_ns[on_ring]
    cam = CameraModel(64, 48, 40.0, 40.0, 32.0, 24.0)
    looks = {"fwd": [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], "left": [[1, 0, 0], [0, 0, 1], [0, -1, 0]],
             "right": [[-1, 0, 0], [0, 0, -1], [0, -1, 0]]}  # base axes of the OpenCV camera frame
    rig = RigCalibration({k: cam for k in looks},
                         {k: make_T(np.array(R, float), np.zeros(3)) for k, R in looks.items()})
    for given in (None, {"s1": np.array([0.0, 0.0, 0.8])}):
        domes = find_domes(traj, rig, None, given, session="x")
        assert len(domes) == 1
        d = domes[0]
        assert abs(d.t_start_ns - t_ring[0]) <= 2e9 and abs(d.t_end_ns - t_ring[-1]) <= 2e9, (
            (d.t_start_ns - t_ring[0]) * 1e-9, (d.t_end_ns - t_ring[-1]) * 1e-9)
        assert np.linalg.norm(d.centre_M[:2] - c) < 0.3
