"""``synthesize(preset, out, seed)``: the whole synthetic world written in the lab's on-disk layout.

::

    out/sessions/<session>/{slam_poses.csv, individual_clouds/cloud_<sec>_<nsec>.pcd, gnss.csv,
                            images/cam<k>/<sec>.<nsec>.jpg, calibration.yaml}
    out/ground_truth/world.json            EPSG, origin, T_E_W, per-session T_M_W, saplings
    out/ground_truth/trajectories/<session>.tum      true T_W_base at the walk rate
    out/ground_truth/domes.json            true dome windows
    out/ground_truth/saplings/<id>/<season>/{mesh.ply, cloud.ply, graph.json, traits.json}
    out/ground_truth/saplings/<id>/<session>/transforms.json   true camera poses (W, re-centred)
    out/ground_truth/renders/<session>/<cam>/<stamp>.{depth.npy, label.png, instance.png}
    out/ground_truth/scene_<season>.ply    the full labelled scene mesh
    out/ground_truth/tls/<id>.las          TLS of each sapling (first session), in W
    out/synth.json, out/contact_sheet.png, out/top_view.png

Every random draw comes from a stream named by (seed, purpose, index), so the same seed gives
byte-identical output and adding a sapling does not change the others.
"""

from __future__ import annotations

import datetime as dt
import io as _bytes_io
import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf
from tqdm import tqdm

from sapling_jax.geometry import interpolate_poses, se3_inverse
from sapling_jax.io import (
    Cloud,
    Frames,
    InputError,
    Trajectory,
    ns_to_image_name,
    ns_to_seconds_text,
    scan_file_name,
    write_bytes,
    write_calibration,
    write_cloud,
    write_gnss_csv,
    write_image,
    write_json,
    write_trajectory,
    write_transforms_json,
)

from . import figures
from .camera import make_light, make_rig, pixel_rays, render
from .earth import earth_anchor
from .gnss import canopy_cover, simulate_gnss
from .lidar import spinning_scan, tls_scan
from .mesh import concat, ply_bytes, sample_surface
from .odometry import drift_trajectory, gravity_aligned_inverse
from .plot import BACKDROP, ground_z, make_plot, static_mesh
from .sapling import SaplingSpec, graph_in_W, grow_sapling, sapling_mesh, sapling_traits, season_variant
from .scene import Scene
from .walk import plan_walk

PRESET_DIR = Path(__file__).resolve().parents[2] / "configs" / "synth"


def load_preset(preset: str | dict) -> dict:
    """A preset by name (``configs/synth/<name>.yaml``) or an already loaded mapping."""
    if isinstance(preset, dict):
        return preset
    path = PRESET_DIR / f"{preset}.yaml"
    if not path.is_file():
        names = sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))
        raise InputError(path, f"unknown synth preset {preset!r} (have {names})")
    return OmegaConf.to_container(OmegaConf.load(path), resolve=True)


def _rng(seed: int, *tag) -> np.random.Generator:
    """The random stream of one purpose: seeded by the run seed and a tag of strings and ints."""
    words = [int(seed)] + [
        int(t)
        if isinstance(t, (int, np.integer))
        else sum(ord(c) * 131**i for i, c in enumerate(str(t))) % (1 << 32)
        for t in tag
    ]
    return np.random.default_rng(words)


def _utc_ns(text: str) -> int:
    t = dt.datetime.fromisoformat(text).replace(tzinfo=dt.timezone.utc)
    return int(round(t.timestamp())) * 1_000_000_000


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = _bytes_io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def _T_base_lidar(cfg: dict) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = cfg["T_base_lidar_xyz"]
    return T


def synthesize(preset: str | dict, out: str | Path, seed: int = 0) -> dict:
    """Write the world of ``preset`` into ``out``; returns the ``synth.json`` summary."""
    cfg = load_preset(preset)
    out = Path(out)
    gt = out / "ground_truth"
    clock = {}
    t_start = time.perf_counter()
    anchor = earth_anchor(
        cfg["earth"]["lat"], cfg["earth"]["lon"], cfg["earth"]["alt"], cfg["earth"].get("epsg")
    )
    sap_cfg = cfg["saplings"]
    plot_cfg = dict(cfg["plot"], n_saplings=len(sap_cfg["heights_m"]))
    plot = make_plot(plot_cfg, _rng(seed, "plot"))
    saplings = []
    for k, h in enumerate(sap_cfg["heights_m"]):
        species = sap_cfg["species"][k % len(sap_cfg["species"])]
        xy = plot.sapling_xy[k]
        pos = np.array([xy[0], xy[1], float(ground_z(plot.terrain, xy))])
        saplings.append(
            grow_sapling(
                f"s{k + 1:02d}",
                SaplingSpec(height_m=float(h), species=species),
                pos,
                _rng(seed, "sapling", k),
            )
        )
    sessions = cfg["sessions"]
    seasons = list(dict.fromkeys(s["season"] for s in sessions))

    # ---- ground truth saplings per season, and scene meshes
    scenes, sap_meshes, season_traits = {}, {}, {}
    for season in seasons:
        meshes = []
        for k, s0 in enumerate(saplings):
            s = season_variant(s0, season)
            mesh = sapling_mesh(s, k + 1, _rng(seed, "sapling-albedo", k, season))
            meshes.append(mesh)
            xyz, nrm, face = sample_surface(
                mesh, sap_cfg["cloud_density_per_m2"], _rng(seed, "cloud", k, season)
            )
            above = xyz[:, 2] >= ground_z(plot.terrain, xyz[:, :2])
            lab = mesh.labels[face[above]]
            cloud = Cloud(xyz[above], rgb=mesh.albedo[face[above]], labels=lab, normals=nrm[above])
            traits = sapling_traits(s, mesh, lab)
            season_traits[(s.id, season)] = traits
            d = gt / "saplings" / s.id / season
            write_bytes(d / "mesh.ply", ply_bytes(mesh))
            write_cloud(d / "cloud.ply", cloud)
            write_json(d / "graph.json", graph_in_W(s))
            write_json(d / "traits.json", traits)
        sap_meshes[season] = meshes
        static = static_mesh(plot, season, _rng(seed, "static", season))
        full = concat([static, *meshes])
        write_bytes(gt / f"scene_{season}.ply", ply_bytes(full))
        scenes[season] = Scene(full, no_shadow_instance=BACKDROP)
    clock["saplings_and_scene_s"] = time.perf_counter() - t_start

    rig = make_rig(cfg["camera"]["width"], cfg["camera"]["height"], cfg["camera"]["hfov_deg"])
    T_base_lidar = _T_base_lidar(cfg["lidar"])
    rig.meta["T_base_lidar"] = T_base_lidar
    rig.meta["T_base_gnss"] = np.r_[cfg["gnss"]["lever_arm_m"]].tolist()
    world_sessions, domes_json, summary_sessions = {}, [], {}
    sheet_frames: list[np.ndarray] = []
    top = {"plot": plot, "saplings": saplings, "sessions": {}}
    for k_s, sc in enumerate(sessions):
        name, season = sc["name"], sc["season"]
        scene = scenes[season]
        sdir = out / "sessions" / name
        t0 = _utc_ns(sc["start_utc"])
        heights = np.array([season_traits[(s.id, season)]["height_m"] for s in saplings])
        walk = plan_walk(plot, heights, cfg["walk"], t0, _rng(seed, "walk", name), variant=k_s)
        T_M_W = gravity_aligned_inverse(walk.T_W_base[0])
        rate = cfg["walk"]["rate_hz"]
        write_trajectory(
            gt / "trajectories" / f"{name}.tum", Trajectory(walk.t_ns, walk.T_W_base, frame="W"), "tum"
        )

        # ---- SLAM output (VILENS) and LiDAR keyframes
        tc = time.perf_counter()
        slam_idx = np.arange(0, len(walk.t_ns), max(1, round(rate / cfg["slam"]["rate_hz"])))
        T_drift, drift = drift_trajectory(walk.T_W_base[slam_idx], cfg["slam"], _rng(seed, "drift", name))
        T_M_base = T_M_W @ T_drift
        write_trajectory(
            sdir / "slam_poses.csv", Trajectory(walk.t_ns[slam_idx], T_M_base, frame=f"M{k_s + 1}"), "vilens"
        )
        err = np.linalg.norm((T_M_W @ walk.T_W_base[slam_idx])[:, :3, 3] - T_M_base[:, :3, 3], axis=1)
        drift.update(
            {
                "end_error_m": float(err[-1]),
                "max_error_m": float(err.max()),
                "end_drift_pct": 100 * float(err[-1]) / max(drift["path_length_m"], 1e-9),
            }
        )
        cloud_idx = slam_idx[:: cfg["slam"]["cloud_every"]]
        lrng = _rng(seed, "lidar", name)
        for i in tqdm(cloud_idx, desc=f"{name} lidar", leave=False):
            scan = spinning_scan(scene, walk.T_W_base[i] @ T_base_lidar, cfg["lidar"], lrng)
            xyz_b = scan.xyz @ T_base_lidar[:3, :3].T + T_base_lidar[:3, 3]
            write_cloud(
                sdir / "individual_clouds" / scan_file_name(int(walk.t_ns[i])),
                Cloud(xyz_b, fields={"intensity": scan.intensity, "ring": scan.ring.astype(np.uint16)}),
            )
        clock[f"{name}_lidar_s"] = time.perf_counter() - tc

        # ---- GNSS at 2 Hz
        gnss_idx = np.arange(0, len(walk.t_ns), max(1, round(rate / cfg["gnss"]["rate_hz"])))
        lever = np.r_[cfg["gnss"]["lever_arm_m"], 1.0]
        antenna = (walk.T_W_base[gnss_idx] @ lever)[:, :3]
        cover = canopy_cover(scene, antenna, cfg["gnss"]["sky_rays"])
        fixes, gtruth = simulate_gnss(
            walk.t_ns[gnss_idx], antenna, cover, anchor, cfg["gnss"], _rng(seed, "gnss", name)
        )
        write_gnss_csv(sdir / "gnss.csv", fixes)
        herr = np.linalg.norm(gtruth["error_W"][gtruth["kept"], :2], axis=1)

        # ---- cameras
        tc = time.perf_counter()
        write_calibration(sdir / "calibration.yaml", rig)
        cam_cfg = cfg["camera"]
        step_walk = max(1, round(rate / cam_cfg["walk_hz"]))
        step_dome = max(1, round(rate / cam_cfg["dome_hz"]))
        idx = np.arange(len(walk.t_ns))
        capture = np.where(walk.in_dome >= 0, idx % step_dome == 0, idx % step_walk == 0)
        cap_idx = np.flatnonzero(capture)
        crng = _rng(seed, "camera", name)
        gain = np.exp(np.cumsum(crng.normal(0, cam_cfg["exposure_sigma"] * 0.45, len(cap_idx))) * 0.5)
        gain = gain / np.exp(np.log(gain).mean()) * cam_cfg.get("exposure", 1.0)
        light = make_light(sc["sun_elevation_deg"], sc["sun_azimuth_deg"], sc.get("overcast", 0.0))
        half_exp = int(cam_cfg["exposure_time_s"] * 0.5e9)
        gt_all = cam_cfg.get("gt_renders", "dome") == "all"
        images: dict[str, list] = {c: [] for c in rig.cameras}
        rays = {c: pixel_rays(cam) for c, cam in rig.cameras.items()}
        for j, i in enumerate(tqdm(cap_idx, desc=f"{name} cameras", leave=False)):
            t = int(walk.t_ns[i])
            B = int(cam_cfg["blur_samples"])
            sub_t = t + (
                np.linspace(-half_exp, half_exp, B).astype(np.int64) if B > 1 else np.zeros(1, np.int64)
            )
            T_sub, _ = interpolate_poses(walk.t_ns, walk.T_W_base, sub_t)
            for cname, cam in rig.cameras.items():
                Tc = [T @ rig.T_base_cam[cname] for T in T_sub]
                r = render(
                    scene,
                    cam,
                    Tc if B > 1 else Tc[0],
                    light,
                    float(gain[j]),
                    cam_cfg["noise_sigma"],
                    crng,
                    rays[cname],
                )
                path = sdir / "images" / cname / ns_to_image_name(t, ".jpg")
                write_image(path, r.rgb)
                images[cname].append(
                    (t, path, walk.T_W_base[i] @ rig.T_base_cam[cname], int(walk.in_dome[i]))
                )
                if gt_all or walk.in_dome[i] >= 0:
                    rdir = gt / "renders" / name / cname
                    stem = ns_to_seconds_text(t)
                    write_bytes(rdir / f"{stem}.depth.npy", _npy_bytes(r.depth))
                    write_image(rdir / f"{stem}.label.png", r.label)
                    write_image(rdir / f"{stem}.instance.png", r.instance)
                if len(sheet_frames) < 16 and j % max(1, len(cap_idx) // 6) == 0 and cname != "cam2":
                    sheet_frames.append(r.rgb)
        clock[f"{name}_cameras_s"] = time.perf_counter() - tc

        # ---- domes: true windows and true camera poses around each sapling
        dome_frames = {}
        for k, t_a, t_b in walk.domes:
            s = saplings[k]
            mesh = sap_meshes[season][k]
            lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
            pad = 0.1 * (hi - lo).max() + 0.05
            centre = 0.5 * (lo + hi)
            paths, cams, poses, stamps = [], [], [], []
            for cname, cam in rig.cameras.items():
                for t, path, T_W_cam, dk in images[cname]:
                    if dk != k:
                        continue
                    pc = se3_inverse(T_W_cam) @ np.r_[centre, 1.0]
                    if pc[2] <= 0.1:
                        continue
                    u, v = cam.fx * pc[0] / pc[2] + cam.cx, cam.fy * pc[1] / pc[2] + cam.cy
                    if 0 <= u < cam.width and 0 <= v < cam.height:
                        paths.append(path)
                        cams.append(cam)
                        poses.append(T_W_cam)
                        stamps.append(t)
            offset = s.position_W.copy()
            poses = np.array(poses).reshape(-1, 4, 4)
            poses[:, :3, 3] -= offset
            frames = Frames(
                paths,
                cams,
                poses,
                np.array(stamps, np.int64),
                offset,
                "W",
                np.stack([lo - pad, hi + pad]) - offset,
                epsg=anchor.epsg,
                T_E_frame=anchor.T_E_W,
                meta={
                    "sapling_id": s.id,
                    "session": name,
                    "season": season,
                    "source": "sapling-jax synth ground truth",
                },
            )
            write_transforms_json(gt / "saplings" / s.id / name / "transforms.json", frames)
            domes_json.append(
                {
                    "sapling_id": s.id,
                    "session": name,
                    "t_start_ns": t_a,
                    "t_end_ns": t_b,
                    "n_frames": len(frames),
                }
            )
            dome_frames[s.id] = len(frames)

        world_sessions[name] = {
            "T_M_W": T_M_W,
            "map_frame": f"M{k_s + 1}",
            "season": season,
            "t_start_ns": int(walk.t_ns[0]),
            "t_end_ns": int(walk.t_ns[-1]),
            "drift": drift,
            "sun_elevation_deg": sc["sun_elevation_deg"],
            "sun_azimuth_deg": sc["sun_azimuth_deg"],
        }
        summary_sessions[name] = {
            "season": season,
            "duration_s": (walk.t_ns[-1] - walk.t_ns[0]) * 1e-9,
            "n_slam_poses": len(slam_idx),
            "n_clouds": len(cloud_idx),
            "n_images_per_cam": len(cap_idx),
            "n_gnss_fixes": len(fixes),
            "gnss_dropped": int((~gtruth["kept"]).sum()),
            "gnss_outliers": int(gtruth["outlier"].sum()),
            "gnss_horizontal_rmse_m": float(np.sqrt(np.mean(herr**2))) if len(herr) else None,
            "gnss_mean_canopy_cover": float(cover.mean()),
            "drift": drift,
            "dome_frames": dome_frames,
        }
        top["sessions"][name] = {
            "walk": walk,
            "slam_W": se3_inverse(T_M_W) @ T_M_base,
            "gnss_W": anchor.from_lla(np.stack([fixes.lat_deg, fixes.lon_deg, fixes.alt_m], 1)),
            "domes": walk.domes,
        }

    # ---- TLS of each sapling in the first session's season
    tls = {}
    if cfg["tls"]["enabled"]:
        tc = time.perf_counter()
        season = sessions[0]["season"]
        for k, s in enumerate(saplings):
            trng = _rng(seed, "tls", k)
            h = season_traits[(s.id, season)]["height_m"]
            a0 = trng.uniform(0, 2 * np.pi)
            parts, stations = [], []
            for j in range(int(cfg["tls"]["stations"])):
                a = a0 + 2 * np.pi * j / cfg["tls"]["stations"]
                xy = s.position_W[:2] + cfg["tls"]["distance_m"] * np.array([np.cos(a), np.sin(a)])
                st = np.array([xy[0], xy[1], float(ground_z(plot.terrain, xy)) + cfg["tls"]["height_m"]])
                xyz, lab, inst, mixed = tls_scan(
                    scenes[season], st, s.position_W, 0.6 * max(h, 0.5), h, cfg["tls"], trng
                )
                parts.append((xyz, lab, mixed, np.full(len(xyz), j, np.uint8)))
                stations.append(st)
            cloud = Cloud(
                np.concatenate([p[0] for p in parts]),
                labels=np.concatenate([p[1] for p in parts]),
                fields={
                    "mixed": np.concatenate([p[2] for p in parts]).astype(np.uint8),
                    "station": np.concatenate([p[3] for p in parts]),
                },
            )
            write_cloud(gt / "tls" / f"{s.id}.las", cloud)
            tls[s.id] = {
                "path": f"tls/{s.id}.las",
                "session": sessions[0]["name"],
                "season": season,
                "frame": "W",
                "stations_W": np.array(stations),
                "n_points": len(cloud),
                "mixed_fraction": float(cloud.fields["mixed"].mean()) if len(cloud) else 0.0,
            }
        clock["tls_s"] = time.perf_counter() - tc

    world = {
        "epsg": anchor.epsg,
        "origin_lat_lon_alt": list(anchor.origin_lat_lon_alt),
        "T_E_W": anchor.T_E_W,
        "frames": {
            "W": "plot frame: x east, y north (UTM grid), z up, metres, origin at the plot centre",
            "E": f"EPSG:{anchor.epsg} easting, northing, ellipsoidal height",
            "M<k>": "session k's SLAM map: origin at its first pose, gravity aligned",
        },
        "sessions": world_sessions,
        "saplings": [
            {
                "id": s.id,
                "species": s.spec.species,
                "position_W": s.position_W,
                "position_E": anchor.T_E_W[:3, :3] @ s.position_W + anchor.T_E_W[:3, 3],
                "lat_lon_alt": anchor.to_lla(s.position_W),
                "height_m": season_traits[(s.id, seasons[0])]["height_m"],
                "traits": {season: season_traits[(s.id, season)] for season in seasons},
            }
            for s in saplings
        ],
        "trees_W": [
            {"position": t.position, "height_m": t.height, "stem_radius_m": t.stem_radius} for t in plot.trees
        ],
        "tls": tls,
        "calibration": {"T_base_lidar": T_base_lidar, "T_base_gnss_xyz": cfg["gnss"]["lever_arm_m"]},
    }
    write_json(gt / "world.json", world)
    write_json(gt / "domes.json", domes_json)
    if sheet_frames:
        write_image(out / "contact_sheet.png", figures.contact_sheet(sheet_frames))
    write_image(out / "top_view.png", figures.top_view(top))
    clock["total_s"] = time.perf_counter() - t_start
    summary = {
        "preset": cfg.get("name", str(preset)),
        "seed": int(seed),
        "epsg": anchor.epsg,
        "sessions": summary_sessions,
        "saplings": [s.id for s in saplings],
        "seasons": seasons,
        "n_domes": len(domes_json),
        "timing_s": clock,
        "config": cfg,
    }
    write_json(out / "synth.json", {k: v for k, v in summary.items() if k != "timing_s"})
    return summary
