"""Synthetic sensors vs ground-truth geometry: camera depth, LiDAR, TLS, GNSS, SLAM drift, determinism."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import open3d as o3d
import pycolmap
from pyproj import Transformer
from test_synth_ply import read_mesh_face_labels

from sapling_jax.geometry import se3_inverse
from sapling_jax.io import (
    read_cloud,
    read_gnss,
    read_image,
    read_pose_graph,
    read_session,
    read_trajectory,
    read_transforms_json,
)


def _world(root: Path) -> dict:
    return json.loads((root / "ground_truth" / "world.json").read_text())


def _scene(root: Path, season: str):
    v, f, lab = read_mesh_face_labels(root / "ground_truth" / f"scene_{season}.ply")
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(v.astype(np.float32), f.astype(np.uint32))
    return rc, lab


def _distance(rc, p: np.ndarray) -> np.ndarray:
    return rc.compute_distance(o3d.core.Tensor(p.astype(np.float32))).numpy()


def test_rendered_depth_and_labels_agree_with_the_mesh(tiny_world):
    w = _world(tiny_world)
    name, meta = next(iter(w["sessions"].items()))
    rc, face_label = _scene(tiny_world, meta["season"])
    frames = read_transforms_json(tiny_world / "ground_truth" / "saplings" / "s01" / name / "transforms.json")
    checked = 0
    for k in range(0, len(frames), max(1, len(frames) // 4)):
        cam, T = frames.cameras[k], frames.T_frame_cam[k].copy()
        T[:3, 3] += frames.offset
        path = frames.image_paths[k]
        stem = path.name[: -len(".jpg")]
        rdir = tiny_world / "ground_truth" / "renders" / name / path.parent.name
        depth = np.load(rdir / f"{stem}.depth.npy")
        label = np.round(read_image(rdir / f"{stem}.label.png")[..., 0] * 255).astype(int)
        assert depth.shape == (cam.height, cam.width)
        j, i = np.nonzero(depth > 0)
        # COLMAP's OPENCV model is the reference for (un)distortion; pixel centres at +0.5
        ref = pycolmap.Camera(model="OPENCV", width=cam.width, height=cam.height,
                              params=[cam.fx, cam.fy, cam.cx, cam.cy, *cam.dist[:4]])
        uv = np.stack([i + 0.5, j + 0.5], 1)
        xy = ref.cam_from_img(uv)
        p_c = np.c_[xy, np.ones(len(xy))] * depth[j, i, None]
        p_w = p_c @ T[:3, :3].T + T[:3, 3]
        d = _distance(rc, p_w)
        assert np.quantile(d, 0.99) < 2e-3 * np.maximum(1.0, depth[j, i].max())
        assert np.allclose(ref.img_from_cam(p_c), uv, atol=1e-3)
        closest = rc.compute_closest_points(o3d.core.Tensor(p_w.astype(np.float32)))["primitive_ids"].numpy()
        assert np.mean(face_label[closest] == label[j, i]) > 0.95
        assert np.all(label[depth == 0] == 255)
        checked += 1
    assert checked >= 3


def test_lidar_points_lie_on_the_mesh_within_range_noise(tiny_world):
    w = _world(tiny_world)
    name, meta = next(iter(w["sessions"].items()))
    rc, _ = _scene(tiny_world, meta["season"])
    s = read_session(tiny_world / "sessions" / name)
    gt = read_trajectory(tiny_world / "ground_truth" / "trajectories" / f"{name}.tum")
    sigma = 0.01  # tiny preset range noise
    resid = []
    for t, path in list(zip(s.scan_t_ns, s.scan_paths))[::4]:
        k = int(np.flatnonzero(gt.t_ns == t)[0])  # scans are stamped on poses of the true trajectory
        c = read_cloud(path)
        p_w = c.xyz @ gt.T[k, :3, :3].T + gt.T[k, :3, 3]
        resid.append(_distance(rc, p_w))
        assert 64 * 120 * 0.3 < len(c) <= 64 * 120
    r = np.concatenate(resid)
    # |distance| ≤ |range error| (the beam meets the surface at an angle), range error ~ N(0, σ)
    assert np.median(r) < 0.6745 * sigma * 1.1
    assert np.quantile(r, 0.999) < 5 * sigma
    assert np.median(r) > 0.1 * sigma  # the noise is really there


def test_tls_points_on_mesh_and_thin_twigs_mixed(tiny_world):
    w = _world(tiny_world)
    tls = w["tls"]["s01"]
    rc, _ = _scene(tiny_world, tls["season"])
    c = read_cloud(tiny_world / "ground_truth" / tls["path"])
    mixed = c.fields["mixed"].astype(bool)
    d = _distance(rc, c.xyz)
    clean = d[~mixed]
    assert np.quantile(clean, 0.99) < 5 * 0.002 + 2e-3  # 2 mm range noise (+ float32 mesh)
    assert mixed.any() and np.median(d[mixed]) > 0.01  # mixed pixels float between surfaces
    assert {0, 1, 2} <= set(np.unique(c.labels).tolist())


def test_geodetic_round_trip_below_a_millimetre(tiny_world):
    w = _world(tiny_world)
    assert w["epsg"] == 32630
    T_E_W = np.array(w["T_E_W"])
    to_geo = Transformer.from_crs("EPSG:32630", "EPSG:4326", always_xy=True)
    to_utm = Transformer.from_crs("EPSG:4326", "EPSG:32630", always_xy=True)
    for s in w["saplings"]:
        p_E = T_E_W[:3, :3] @ np.array(s["position_W"]) + T_E_W[:3, 3]
        assert np.allclose(p_E, s["position_E"], atol=1e-6)
        lat, lon, _ = s["lat_lon_alt"]
        e, n = to_utm.transform(lon, lat)
        assert np.hypot(e - p_E[0], n - p_E[1]) < 1e-3
        lon2, lat2 = to_geo.transform(*p_E[:2])
        assert abs(lat2 - lat) < 1e-8 and abs(lon2 - lon) < 1e-8
    lat0, lon0, _ = w["origin_lat_lon_alt"]
    assert 51.7 < lat0 < 51.8 and -1.4 < lon0 < -1.3  # Wytham Woods


def test_gnss_rate_noise_dropouts(tiny_world):
    w = _world(tiny_world)
    T_E_W = np.array(w["T_E_W"])
    to_utm = Transformer.from_crs("EPSG:4326", f"EPSG:{w['epsg']}", always_xy=True)
    for name in w["sessions"]:
        fixes = read_gnss(tiny_world / "sessions" / name / "gnss.csv")
        gt = read_trajectory(tiny_world / "ground_truth" / "trajectories" / f"{name}.tum")
        dt = np.diff(fixes.t_ns)
        assert np.all(dt % 500_000_000 == 0) and np.min(dt) == 500_000_000  # 2 Hz, with gaps
        expected = (gt.t_ns[-1] - gt.t_ns[0]) // 500_000_000 + 1
        assert 0.4 * expected < len(fixes) < expected  # dropouts
        idx = np.searchsorted(gt.t_ns, fixes.t_ns)
        antenna = (gt.T[idx] @ np.r_[w["calibration"]["T_base_gnss_xyz"], 1.0])[:, :3]
        e, n = to_utm.transform(fixes.lon_deg, fixes.lat_deg)
        err = np.hypot(e - (antenna[:, 0] + T_E_W[0, 3]), n - (antenna[:, 1] + T_E_W[1, 3]))
        assert 1.0 < np.median(err) < 6.0  # metre-level consumer GNSS under canopy
        reported = np.sqrt(fixes.cov_enu[:, 0, 0])
        # the receiver reports metre-level sigmas: sigma_open_m (1.2) x lognormal(-0.2, 0.25) stays above 0.3 to 4.4 std
        assert np.all((reported > 0.3) & (reported < 8.0))
        assert 0.7 < np.median(reported) < 3.0


def test_slam_output_drifts_in_its_own_map_frame(tiny_world):
    w = _world(tiny_world)
    starts = []
    for name, meta in w["sessions"].items():
        slam = read_trajectory(tiny_world / "sessions" / name / "slam_poses.csv")
        graph = read_pose_graph(tiny_world / "sessions" / name / "slam_pose_graph.g2o")
        assert np.array_equal(graph.t_ns, slam.t_ns) and np.allclose(graph.T, slam.T, atol=1e-12)
        assert len(graph.edges) == len(slam) - 1
        gt = read_trajectory(tiny_world / "ground_truth" / "trajectories" / f"{name}.tum")
        idx = np.searchsorted(gt.t_ns, slam.t_ns)
        assert np.array_equal(gt.t_ns[idx], slam.t_ns)
        T_M_W = np.array(meta["T_M_W"])
        true_M = T_M_W @ gt.T[idx]
        err = np.linalg.norm(slam.positions - true_M[:, :3, 3], axis=1)
        length = np.linalg.norm(np.diff(gt.positions[idx], axis=0), axis=1).sum()
        assert err[0] < 0.03  # the map starts at the first pose (jitter only)
        assert 0.01 < err.max() < 0.03 * length  # drift beyond the jitter, below 3 % of the distance walked
        jitter = np.diff(slam.positions - true_M[:, :3, 3], axis=0)
        assert 1e-3 < np.std(jitter) < 2e-2  # mm–cm pose noise
        assert abs(np.linalg.det(T_M_W[:3, :3]) - 1) < 1e-9 and abs(T_M_W[2, 0]) < 1e-12  # gravity aligned
        starts.append(np.linalg.inv(T_M_W))
    assert np.linalg.norm(starts[0][:3, 3] - starts[1][:3, 3]) > 0.1 or not np.allclose(starts[0], starts[1])


def test_drift_magnitude_on_a_long_walk():
    """The demo/plot drift parameters on a 300 m lawnmower: end error ~0.3–1.5 % of the distance."""
    from sapling_jax.synth.odometry import drift_trajectory
    from sapling_jax.synth.world import load_preset

    t = np.arange(0, 300.0, 0.5)  # 1 m/s, 2 Hz, rows of 30 m alternating direction, 5 m apart
    x = np.abs((t % 60.0) - 30.0)
    y = 5.0 * (t // 30.0)
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, 0, 3], T[:, 1, 3] = x, y
    ends = []
    for seed in range(8):
        drifted, _ = drift_trajectory(T, load_preset("plot")["slam"], np.random.default_rng(seed))
        ends.append(np.linalg.norm(drifted[-1, :3, 3] - T[-1, :3, 3]) / 300.0)
    assert 0.003 < np.median(ends) < 0.015


def test_domes_look_at_their_sapling(tiny_world):
    w = _world(tiny_world)
    domes = json.loads((tiny_world / "ground_truth" / "domes.json").read_text())
    assert {d["session"] for d in domes} == set(w["sessions"])
    pos = {s["id"]: np.array(s["position_W"]) for s in w["saplings"]}
    for d in domes:
        f = read_transforms_json(tiny_world / "ground_truth" / "saplings" / d["sapling_id"] / d["session"] /
                                 "transforms.json")
        assert f.frame == "W" and np.allclose(f.offset, pos[d["sapling_id"]])
        assert np.allclose(f.T_E_frame, w["T_E_W"]) and f.epsg == w["epsg"]
        assert len(f) >= 10 and np.all((f.t_ns >= d["t_start_ns"]) & (f.t_ns <= d["t_end_ns"]))
        centre = f.aabb.mean(0)
        for T in f.T_frame_cam:
            p = se3_inverse(T) @ np.r_[centre, 1.0]
            assert p[2] > 0.3 and abs(p[0] / p[2]) < 1.0  # in front of the camera, inside the 90° field


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_gives_byte_identical_output(tiny_world, tmp_path):
    from sapling_jax.synth.world import synthesize

    synthesize("tiny", tmp_path / "again", seed=0)
    a, b = _digest(tiny_world), _digest(tmp_path / "again")
    assert a.keys() == b.keys() and len(a) > 100
    assert [k for k in a if a[k] != b[k]] == []


def test_cli_rejects_an_unknown_preset(tmp_path):
    # a subprocess, as a user runs it (in-process Hydra apps leave logging bound to pytest's capture streams)
    import subprocess

    res = subprocess.run([sys.executable, "-m", "sapling_jax.cli", "synth", "preset=nope", f"out={tmp_path}"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2
    err = [line for line in res.stderr.strip().splitlines() if line.strip()]
    assert len(err) == 1 and "nope.yaml" in err[0] and "unknown synth preset" in err[0]
