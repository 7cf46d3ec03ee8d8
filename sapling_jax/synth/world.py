"""``synthesize(preset, out, seed)``: the whole synthetic world written in the lab's on-disk layout.

::

    out/sessions/<session>/{slam_poses.csv, slam_pose_graph.g2o, individual_clouds/cloud_<sec>_<nsec>.pcd,
                            gnss.csv, images/cam<k>/<sec>.<nsec>.jpg, calibration.yaml}
    out/ground_truth/world.json            EPSG, origin, T_E_W, per-session T_M_W, saplings
    out/ground_truth/trajectories/<session>.tum      true T_W_base at the walk rate
    out/ground_truth/domes.json            true dome windows
    out/ground_truth/saplings/<id>/<season>/{mesh.ply, cloud.ply, graph.json, traits.json}
    out/ground_truth/saplings/<id>/<session>/transforms.json   true camera poses (W, re-centred)
    out/ground_truth/renders/<session>/<cam>/<stamp>.{depth.npy, label.png, instance.png}
    out/ground_truth/scene_<season>.ply    the full labelled scene mesh
    out/ground_truth/tls/<id>.las          TLS of each sapling (first session), in W
    out/synth.json, out/contact_sheet.png, out/top_view.png

Every random draw comes from a named stream (:mod:`.seeding`), so the same seed gives byte-identical
output. Wall-clock timings are returned (and logged) but kept out of ``synth.json`` for that reason.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from sapling_jax.io import Cloud, InputError, write_bytes, write_cloud, write_image, write_json

from . import figures
from .camera import make_rig
from .earth import earth_anchor
from .lidar import tls_scan
from .mesh import concat, ply_bytes, sample_surface
from .plot import BACKDROP, Plot, ground_z, make_plot, static_mesh
from .sapling import (
    Sapling,
    SaplingSpec,
    graph_in_W,
    grow_sapling,
    sapling_mesh,
    sapling_traits,
    season_variant,
)
from .scene import Scene
from .seeding import stream
from .session import World, simulate_session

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


def _grow(cfg: dict, plot: Plot, seed: int) -> list[Sapling]:
    sap = cfg["saplings"]
    out = []
    for k, h in enumerate(sap["heights_m"]):
        xy = plot.sapling_xy[k]
        pos = np.array([xy[0], xy[1], float(ground_z(plot.terrain, xy))])
        spec = SaplingSpec(height_m=float(h), species=sap["species"][k % len(sap["species"])])
        out.append(grow_sapling(f"s{k + 1:02d}", spec, pos, stream(seed, "sapling", k)))
    return out


def _season_truth(cfg: dict, plot: Plot, saplings: list[Sapling], season: str, seed: int, gt: Path):
    """Write each sapling's truth for ``season``; returns (scene, sapling meshes, traits by id)."""
    meshes, traits = [], {}
    for k, s0 in enumerate(saplings):
        s = season_variant(s0, season)
        mesh = sapling_mesh(s, k + 1, stream(seed, "sapling-albedo", k, season))
        meshes.append(mesh)
        xyz, nrm, face = sample_surface(
            mesh, cfg["saplings"]["cloud_density_per_m2"], stream(seed, "cloud", k, season)
        )
        above = xyz[:, 2] >= ground_z(plot.terrain, xyz[:, :2])  # the buried stem base is not observable
        lab = mesh.labels[face[above]]
        traits[s.id] = sapling_traits(s, mesh, lab)
        d = gt / "saplings" / s.id / season
        write_bytes(d / "mesh.ply", ply_bytes(mesh))
        write_cloud(
            d / "cloud.ply", Cloud(xyz[above], rgb=mesh.albedo[face[above]], labels=lab, normals=nrm[above])
        )
        write_json(d / "graph.json", graph_in_W(s))
        write_json(d / "traits.json", traits[s.id])
    full = concat([static_mesh(plot, season, stream(seed, "static", season)), *meshes])
    write_bytes(gt / f"scene_{season}.ply", ply_bytes(full))
    return Scene(full, no_shadow_instance=BACKDROP), meshes, traits


def _tls(w: World, session: dict) -> dict:
    """TLS stations around every sapling (first session's season), one LAS per sapling in W."""
    t_cfg, season = w.cfg["tls"], session["season"]
    out = {}
    for k, s in enumerate(w.saplings):
        rng = stream(w.seed, "tls", k)
        h = float(w.heights[season][k])
        a0 = rng.uniform(0, 2 * np.pi)
        parts, stations = [], []
        for j in range(int(t_cfg["stations"])):
            a = a0 + 2 * np.pi * j / t_cfg["stations"]
            xy = s.position_W[:2] + t_cfg["distance_m"] * np.array([np.cos(a), np.sin(a)])
            st = np.array([xy[0], xy[1], float(ground_z(w.plot.terrain, xy)) + t_cfg["height_m"]])
            xyz, lab, _, mixed = tls_scan(
                w.scenes[season], st, s.position_W, 0.6 * max(h, 0.5), h, t_cfg, rng
            )
            parts.append((xyz, lab, mixed, np.full(len(xyz), j, np.uint8)))
            stations.append(st)
        fields = {
            "mixed": np.concatenate([p[2] for p in parts]).astype(np.uint8),
            "station": np.concatenate([p[3] for p in parts]),
        }
        cloud = Cloud(
            np.concatenate([p[0] for p in parts]), labels=np.concatenate([p[1] for p in parts]), fields=fields
        )
        write_cloud(w.gt / "tls" / f"{s.id}.las", cloud)
        out[s.id] = {
            "path": f"tls/{s.id}.las",
            "session": session["name"],
            "season": season,
            "frame": "W",
            "stations_W": np.array(stations),
            "n_points": len(cloud),
            "mixed_fraction": float(fields["mixed"].mean()) if len(cloud) else 0.0,
        }
    return out


def synthesize(preset: str | dict, out: str | Path, seed: int = 0) -> dict:
    """Write the world of ``preset`` into ``out``; returns the ``synth.json`` summary plus ``timing_s``."""
    cfg = load_preset(preset)
    out = Path(out)
    gt = out / "ground_truth"
    t_start = time.perf_counter()
    e = cfg["earth"]
    anchor = earth_anchor(e["lat"], e["lon"], e["alt"], e.get("epsg"))
    plot = make_plot(dict(cfg["plot"], n_saplings=len(cfg["saplings"]["heights_m"])), stream(seed, "plot"))
    saplings = _grow(cfg, plot, seed)
    sessions = cfg["sessions"]
    seasons = list(dict.fromkeys(s["season"] for s in sessions))
    scenes, meshes, traits = {}, {}, {}
    for season in seasons:
        scenes[season], meshes[season], traits[season] = _season_truth(cfg, plot, saplings, season, seed, gt)
    clock = {"saplings_and_scene_s": time.perf_counter() - t_start}
    heights = {se: np.array([traits[se][s.id]["height_m"] for s in saplings]) for se in seasons}
    rig = make_rig(cfg["camera"]["width"], cfg["camera"]["height"], cfg["camera"]["hfov_deg"])
    T_base_lidar = np.eye(4)
    T_base_lidar[:3, 3] = cfg["lidar"]["T_base_lidar_xyz"]
    rig.meta["T_base_lidar"] = T_base_lidar
    rig.meta["T_base_gnss"] = np.r_[cfg["gnss"]["lever_arm_m"]].tolist()
    w = World(cfg, int(seed), out, plot, saplings, scenes, meshes, heights, anchor, rig, T_base_lidar)

    results = {}
    for k_s, sc in enumerate(sessions):
        results[sc["name"]] = simulate_session(w, k_s, sc)
        clock.update(results[sc["name"]].clock)
    tls = {}
    if cfg["tls"]["enabled"]:
        tc = time.perf_counter()
        tls = _tls(w, sessions[0])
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
        "sessions": {name: r.world_entry for name, r in results.items()},
        "saplings": [
            {
                "id": s.id,
                "species": s.spec.species,
                "position_W": s.position_W,
                "position_E": anchor.T_E_W[:3, :3] @ s.position_W + anchor.T_E_W[:3, 3],
                "lat_lon_alt": anchor.to_lla(s.position_W),
                "height_m": traits[seasons[0]][s.id]["height_m"],
                "traits": {se: traits[se][s.id] for se in seasons},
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
    write_json(gt / "domes.json", [d for r in results.values() for d in r.domes])
    sheet = [f for r in results.values() for f in r.sheet][:16]
    if sheet:
        write_image(out / "contact_sheet.png", figures.contact_sheet(sheet))
    top = {"plot": plot, "saplings": saplings, "sessions": {name: r.top for name, r in results.items()}}
    write_image(out / "top_view.png", figures.top_view(top))
    clock["total_s"] = time.perf_counter() - t_start
    summary = {
        "preset": cfg.get("name", str(preset)),
        "seed": int(seed),
        "epsg": anchor.epsg,
        "sessions": {name: r.summary for name, r in results.items()},
        "saplings": [s.id for s in saplings],
        "seasons": seasons,
        "n_domes": sum(len(r.domes) for r in results.values()),
        "config": cfg,
    }
    write_json(out / "synth.json", summary)
    return {**summary, "timing_s": clock}
