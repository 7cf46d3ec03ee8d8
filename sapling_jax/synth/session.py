"""One capture session of the handheld device, written in the lab layout ``sessions/<name>/``.

The walk gives the true ``T_W_base(t)``; from it come the VILENS-like SLAM output in the session's map
frame ``M_k`` (:mod:`.odometry`), LiDAR keyframes in the base frame, 2 Hz GNSS, the three camera
streams, and the ground truth of the session (true TUM trajectory, dome windows and per-dome
``transforms.json`` with the true camera poses in W, depth / label renders of the dome frames).
"""

from __future__ import annotations

import io as _bytes_io
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sapling_jax.geometry import interpolate_poses, se3_inverse
from sapling_jax.io import (
    Cloud,
    Frames,
    PoseGraph,
    PoseGraphEdge,
    RigCalibration,
    Trajectory,
    ns_to_image_name,
    ns_to_seconds_text,
    scan_file_name,
    write_bytes,
    write_calibration,
    write_cloud,
    write_gnss_csv,
    write_image,
    write_pose_graph,
    write_trajectory,
    write_transforms_json,
)
from sapling_jax.io.cameras import pixel_rays

from .camera import make_light, render
from .earth import EarthAnchor
from .gnss import canopy_cover, simulate_gnss
from .lidar import spinning_scan
from .mesh import TriMesh
from .odometry import drift_trajectory, gravity_aligned_inverse
from .plot import Plot
from .sapling import Sapling
from .scene import Scene
from .seeding import stream
from .walk import Walk, plan_walk


@dataclass
class World:
    """What every session sees: config, plot, saplings, per-season scenes and sapling meshes, rig, anchor."""

    cfg: dict
    seed: int
    out: Path
    plot: Plot
    saplings: list[Sapling]
    scenes: dict[str, Scene]
    sapling_meshes: dict[str, list[TriMesh]]
    heights: dict[str, np.ndarray]
    anchor: EarthAnchor
    rig: RigCalibration
    T_base_lidar: np.ndarray

    @property
    def gt(self) -> Path:
        return self.out / "ground_truth"


@dataclass
class SessionResult:
    world_entry: dict
    summary: dict
    domes: list[dict]
    top: dict
    sheet: list[np.ndarray] = field(default_factory=list)
    clock: dict = field(default_factory=dict)


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = _bytes_io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def _odometry_graph(traj: Trajectory, cfg: dict) -> PoseGraph:
    """The VILENS pose graph of the SLAM output: its poses and odometry edges ``T_ij = T_i⁻¹ T_j`` with the
    random-walk information ``diag(1/σ_t², …, 1/σ_r², …)`` of each step (no loop closures)."""
    T = traj.T
    rel = se3_inverse(T[:-1]) @ T[1:]
    d = np.maximum(np.linalg.norm(rel[:, :3, 3], axis=1), 0.05)
    s_t = np.maximum(cfg["rw_sigma_t_m"] * np.sqrt(d), 1e-3)
    s_r = np.maximum(np.deg2rad(cfg["rw_sigma_r_deg"]) * np.sqrt(d), 1e-4)
    info = np.concatenate([np.repeat(s_t[:, None] ** -2, 3, 1), np.repeat(s_r[:, None] ** -2, 3, 1)], 1)
    edges = [PoseGraphEdge(i, i + 1, rel[i], np.diag(info[i])) for i in range(len(rel))]
    return PoseGraph(traj.ids, traj.t_ns, T, edges)


def _slam_output(w: World, name: str, k_s: int, walk: Walk, T_M_W: np.ndarray) -> tuple[np.ndarray, dict]:
    """Drifted poses at the SLAM rate, written as ``slam_poses.csv``; returns (indices into walk, drift)."""
    rate = w.cfg["walk"]["rate_hz"]
    idx = np.arange(0, len(walk.t_ns), max(1, round(rate / w.cfg["slam"]["rate_hz"])))
    T_drift, drift = drift_trajectory(walk.T_W_base[idx], w.cfg["slam"], stream(w.seed, "drift", name))
    T_M_base = T_M_W @ T_drift
    traj = Trajectory(walk.t_ns[idx], T_M_base, frame=f"M{k_s + 1}")
    write_trajectory(w.out / "sessions" / name / "slam_poses.csv", traj, "vilens")
    write_pose_graph(w.out / "sessions" / name / "slam_pose_graph.g2o", _odometry_graph(traj, w.cfg["slam"]))
    err = np.linalg.norm((T_M_W @ walk.T_W_base[idx])[:, :3, 3] - T_M_base[:, :3, 3], axis=1)
    drift.update(
        {
            "end_error_m": float(err[-1]),
            "max_error_m": float(err.max()),
            "end_drift_pct": 100 * float(err[-1]) / max(drift["path_length_m"], 1e-9),
            "T_M_base": T_M_base,
        }
    )
    return idx, drift


def _lidar(w: World, name: str, scene: Scene, walk: Walk, idx: np.ndarray) -> None:
    rng = stream(w.seed, "lidar", name)
    T_bl = w.T_base_lidar
    for i in tqdm(idx, desc=f"{name} lidar", leave=False):
        scan = spinning_scan(scene, walk.T_W_base[i] @ T_bl, w.cfg["lidar"], rng)
        xyz_b = scan.xyz @ T_bl[:3, :3].T + T_bl[:3, 3]
        cloud = Cloud(xyz_b, fields={"intensity": scan.intensity, "ring": scan.ring.astype(np.uint16)})
        write_cloud(
            w.out / "sessions" / name / "individual_clouds" / scan_file_name(int(walk.t_ns[i])), cloud
        )


def _gnss(w: World, name: str, scene: Scene, walk: Walk) -> tuple:
    g = w.cfg["gnss"]
    idx = np.arange(0, len(walk.t_ns), max(1, round(w.cfg["walk"]["rate_hz"] / g["rate_hz"])))
    antenna = (walk.T_W_base[idx] @ np.r_[g["lever_arm_m"], 1.0])[:, :3]
    cover = canopy_cover(scene, antenna, g["sky_rays"])
    fixes, truth = simulate_gnss(walk.t_ns[idx], antenna, cover, w.anchor, g, stream(w.seed, "gnss", name))
    write_gnss_csv(w.out / "sessions" / name / "gnss.csv", fixes)
    return fixes, truth


def _sees(cam, T_W_cam: np.ndarray, p_W: np.ndarray) -> bool:
    """Whether the point ``p_W`` is in front of the camera and projects inside its image (pinhole)."""
    pc = se3_inverse(T_W_cam) @ np.r_[p_W, 1.0]
    if pc[2] <= 0.1:
        return False
    u, v = cam.fx * pc[0] / pc[2] + cam.cx, cam.fy * pc[1] / pc[2] + cam.cy
    return bool(0 <= u < cam.width and 0 <= v < cam.height)


def _sapling_box(mesh: TriMesh) -> tuple[np.ndarray, np.ndarray]:
    return mesh.vertices.min(0), mesh.vertices.max(0)


def _cameras(w: World, name: str, sc: dict, scene: Scene, walk: Walk, sheet: list) -> tuple[dict, int]:
    """Render and write every capture; returns per camera [(t_ns, path, T_W_cam, dome index)].

    Depth / label / instance renders are kept for the frames of a dome that see its sapling (all frames
    with ``gt_renders: all``)."""
    cam_cfg, rig = w.cfg["camera"], w.rig
    sdir = w.out / "sessions" / name
    write_calibration(sdir / "calibration.yaml", rig)
    rate = w.cfg["walk"]["rate_hz"]
    step_walk = max(1, round(rate / cam_cfg["walk_hz"]))
    step_dome = max(1, round(rate / cam_cfg["dome_hz"]))
    idx = np.arange(len(walk.t_ns))
    cap_idx = np.flatnonzero(np.where(walk.in_dome >= 0, idx % step_dome == 0, idx % step_walk == 0))
    rng = stream(w.seed, "camera", name)
    # auto-exposure wanders slowly (a log-normal random walk around the nominal exposure)
    gain = np.exp(np.cumsum(rng.normal(0, cam_cfg["exposure_sigma"] * 0.45, len(cap_idx))) * 0.5)
    gain = gain / np.exp(np.log(gain).mean()) * cam_cfg.get("exposure", 1.0)
    light = make_light(sc["sun_elevation_deg"], sc["sun_azimuth_deg"], sc.get("overcast", 0.0))
    half_exp = int(cam_cfg["exposure_time_s"] * 0.5e9)
    n_blur = int(cam_cfg["blur_samples"])
    gt_all = cam_cfg.get("gt_renders", "dome") == "all"
    centres = [np.mean(_sapling_box(m), axis=0) for m in w.sapling_meshes[sc["season"]]]
    images: dict[str, list] = {c: [] for c in rig.cameras}
    rays = {c: pixel_rays(cam) for c, cam in rig.cameras.items()}
    for j, i in enumerate(tqdm(cap_idx, desc=f"{name} cameras", leave=False)):
        t = int(walk.t_ns[i])
        offsets = (
            np.linspace(-half_exp, half_exp, n_blur).astype(np.int64) if n_blur > 1 else np.zeros(1, np.int64)
        )
        T_sub, _ = interpolate_poses(walk.t_ns, walk.T_W_base, t + offsets)
        for cname, cam in rig.cameras.items():
            Tc = [T @ rig.T_base_cam[cname] for T in T_sub]
            r = render(
                scene,
                cam,
                Tc if n_blur > 1 else Tc[0],
                light,
                float(gain[j]),
                cam_cfg["noise_sigma"],
                rng,
                rays[cname],
            )
            path = sdir / "images" / cname / ns_to_image_name(t, ".jpg")
            write_image(path, r.rgb)
            T_W_cam = walk.T_W_base[i] @ rig.T_base_cam[cname]
            k = int(walk.in_dome[i])
            images[cname].append((t, path, T_W_cam, k))
            if gt_all or (k >= 0 and _sees(cam, T_W_cam, centres[k])):
                rdir = w.gt / "renders" / name / cname
                stem = ns_to_seconds_text(t)
                write_bytes(rdir / f"{stem}.depth.npy", _npy_bytes(r.depth))
                write_image(rdir / f"{stem}.label.png", r.label)
                write_image(rdir / f"{stem}.instance.png", r.instance)
            if len(sheet) < 16 and j % max(1, len(cap_idx) // 6) == 0 and cname != "cam2":
                sheet.append(r.rgb)
    return images, len(cap_idx)


def _domes(w: World, name: str, season: str, walk: Walk, images: dict) -> list[dict]:
    """Per dome: the true window and a ``transforms.json`` of the frames that see the sapling
    (true poses in W, re-centred on the sapling's base, ``aabb`` around its mesh)."""
    entries = []
    for k, t_a, t_b in walk.domes:
        s = w.saplings[k]
        mesh = w.sapling_meshes[season][k]
        lo, hi = _sapling_box(mesh)
        pad = 0.1 * (hi - lo).max() + 0.05
        centre = 0.5 * (lo + hi)
        paths, cams, poses, stamps = [], [], [], []
        for cname, cam in w.rig.cameras.items():
            for t, path, T_W_cam, dk in images[cname]:
                if dk == k and _sees(cam, T_W_cam, centre):
                    paths.append(path)
                    cams.append(cam)
                    poses.append(T_W_cam)
                    stamps.append(t)
        offset = s.position_W.copy()
        poses = np.array(poses).reshape(-1, 4, 4)
        poses[:, :3, 3] -= offset
        meta = {
            "sapling_id": s.id,
            "session": name,
            "season": season,
            "source": "sapling-jax synth ground truth",
        }
        frames = Frames(
            paths,
            cams,
            poses,
            np.array(stamps, np.int64),
            offset,
            "W",
            np.stack([lo - pad, hi + pad]) - offset,
            epsg=w.anchor.epsg,
            T_E_frame=w.anchor.T_E_W,
            meta=meta,
        )
        write_transforms_json(w.gt / "saplings" / s.id / name / "transforms.json", frames)
        entries.append(
            {"sapling_id": s.id, "session": name, "t_start_ns": t_a, "t_end_ns": t_b, "n_frames": len(frames)}
        )
    return entries


def simulate_session(w: World, k_s: int, sc: dict) -> SessionResult:
    """Session ``k_s`` described by ``sc`` (name, season, start_utc, sun_elevation_deg, sun_azimuth_deg)."""
    import datetime as dt

    name, season = sc["name"], sc["season"]
    scene = w.scenes[season]
    start = dt.datetime.fromisoformat(sc["start_utc"]).replace(tzinfo=dt.timezone.utc)
    t0 = int(round(start.timestamp())) * 1_000_000_000
    walk = plan_walk(w.plot, w.heights[season], w.cfg["walk"], t0, stream(w.seed, "walk", name), variant=k_s)
    T_M_W = gravity_aligned_inverse(walk.T_W_base[0])
    write_trajectory(
        w.gt / "trajectories" / f"{name}.tum", Trajectory(walk.t_ns, walk.T_W_base, frame="W"), "tum"
    )
    clock = {}
    tc = time.perf_counter()
    slam_idx, drift = _slam_output(w, name, k_s, walk, T_M_W)
    T_M_base = drift.pop("T_M_base")
    cloud_idx = slam_idx[:: w.cfg["slam"]["cloud_every"]]
    _lidar(w, name, scene, walk, cloud_idx)
    clock[f"{name}_lidar_s"] = time.perf_counter() - tc
    fixes, gtruth = _gnss(w, name, scene, walk)
    tc = time.perf_counter()
    sheet: list[np.ndarray] = []
    images, n_cap = _cameras(w, name, sc, scene, walk, sheet)
    clock[f"{name}_cameras_s"] = time.perf_counter() - tc
    domes = _domes(w, name, season, walk, images)
    herr = np.linalg.norm(gtruth["error_W"][gtruth["kept"], :2], axis=1)
    world_entry = {
        "T_M_W": T_M_W,
        "map_frame": f"M{k_s + 1}",
        "season": season,
        "t_start_ns": int(walk.t_ns[0]),
        "t_end_ns": int(walk.t_ns[-1]),
        "drift": drift,
        "sun_elevation_deg": sc["sun_elevation_deg"],
        "sun_azimuth_deg": sc["sun_azimuth_deg"],
    }
    summary = {
        "season": season,
        "duration_s": (walk.t_ns[-1] - walk.t_ns[0]) * 1e-9,
        "n_slam_poses": len(slam_idx),
        "n_clouds": len(cloud_idx),
        "n_images_per_cam": n_cap,
        "n_gnss_fixes": len(fixes),
        "gnss_dropped": int((~gtruth["kept"]).sum()),
        "gnss_outliers": int(gtruth["outlier"].sum()),
        "gnss_horizontal_rmse_m": float(np.sqrt(np.mean(herr**2))) if len(herr) else None,
        "gnss_mean_canopy_cover": float(gtruth["cover"].mean()),
        "drift": drift,
        "dome_frames": {d["sapling_id"]: d["n_frames"] for d in domes},
    }
    gnss_W = w.anchor.from_lla(np.stack([fixes.lat_deg, fixes.lon_deg, fixes.alt_m], 1))
    top = {"walk": walk, "slam_W": se3_inverse(T_M_W) @ T_M_base, "gnss_W": gnss_W, "domes": walk.domes}
    return SessionResult(world_entry, summary, domes, top, sheet, clock)
