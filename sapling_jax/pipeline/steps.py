"""The steps of a plot run (see :mod:`sapling_jax.pipeline.run`), level by level.

Each step composes a stage's config, runs it (or reuses its cached folder) and reads back the
stage's JSON summary; nothing here computes geometry itself — that is the stages' job.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from sapling_jax.io import InputError, write_json
from sapling_jax.pipeline.cache import config_key, run_cached
from sapling_jax.pipeline.run import PlotRun, fingerprint, read_json

log = logging.getLogger("sapling_jax.run")

CLOUD_EXT = (".las", ".laz", ".ply", ".pcd", ".xyz", ".e57")


def list_sessions(plot: Path, selected=None) -> list[tuple[str, Path]]:
    """``(name, folder)`` of every session in ``plot/sessions`` (sorted, optionally restricted)."""
    root = plot / "sessions"
    if not root.is_dir():
        raise InputError(root, "no sessions/ folder: a plot holds sessions/<id>/slam_poses.csv …")
    sessions = [(p.name, p) for p in sorted(root.iterdir()) if (p / "slam_poses.csv").exists()]
    if selected:
        keep = {str(s) for s in selected}
        sessions = [s for s in sessions if s[0] in keep]
    if not sessions:
        raise InputError(root, "no session with a slam_poses.csv")
    return sessions


def georef_sessions(run: PlotRun, sessions) -> dict[str, dict]:
    """Level 3 per session: ``T_E_Mk`` from its GNSS fixes (a session without usable GNSS is skipped)."""
    out = {}
    for name, folder in sessions:
        gnss = [p for p in (folder / "gnss.csv", *sorted(folder.glob("*.nmea"))) if p.exists()]
        if not gnss:
            log.info("[georef] %s: no GNSS, skipped", name)
            continue
        stage_dir = run.out / "map" / "georef" / name
        res = run.attempt(f"georef {name}", lambda f=folder, d=stage_dir, g=gnss: run.stage(
            "georef", d, [f"session={f}"], inputs=[f / "slam_poses.csv", *g]))
        if res is not None:
            out[name] = {**read_json(stage_dir / "georef.json"), "dir": stage_dir, "key": res.key}
    return out


def tls_reference(run: PlotRun, plot: Path, sapling_id: str, truth_id: str | None, merged: dict) -> Path | None:
    """The TLS cloud of a sapling in ``M1``, or None.

    ``plot/tls/<id>.*`` is taken as registered to the map already (a surveyed TLS). A synthetic
    world's ``ground_truth/tls/<truth id>.*`` is in its world frame W and is moved into ``M1`` with
    the true ``T_M1_W`` — evaluation only: the NeRF cloud it is compared with never sees the truth.
    """
    from sapling_jax.io import read_cloud, write_cloud

    for ext in CLOUD_EXT:
        if (plot / "tls" / f"{sapling_id}{ext}").exists():
            return plot / "tls" / f"{sapling_id}{ext}"
    if truth_id is None or merged.get("T_M1_W") is None:
        return None
    src = next((plot / "ground_truth" / "tls" / f"{truth_id}{e}" for e in CLOUD_EXT
                if (plot / "ground_truth" / "tls" / f"{truth_id}{e}").exists()), None)
    if src is None:
        return None
    folder = run.out / "map" / "tls_M1" / sapling_id

    def place(where: Path) -> dict:
        write_cloud(where / "tls.ply", read_cloud(src).transformed(merged["T_M1_W"]))
        return {"source": str(src)}

    run.outcomes.append(run_cached("tls_M1", folder, config_key({"src": str(src), "T": merged["T_M1_W"]}), place,
                                   force=run.force, log=log.info))
    return folder / "tls.ply"


def tls_traits(run: PlotRun, sapling_id: str, tls: Path, centre_M1, lidar_map: Path | None = None
               ) -> tuple[Path, str]:
    """The TLS reference's traits, measured once per sapling (every session's ``compare`` reuses them).

    The TLS scan holds the ground and its neighbours, so it is cut to the column
    (``tls_column.half_width_m``, ``tls_column.height_m``) about the sapling's centre in ``M1``, a box that
    does not depend on any session's NeRF, and that cut goes through the ``traits`` stage — with ``lidar_map``
    its height above the map's ground at the stem, as the NeRF clouds' (the column's lowest point lies under
    the stem's ground on a slope: +6 cm on the demo's s01). Returns the ``traits.json`` path and the stage key.
    """
    from sapling_jax.eval.cloud_metrics import reference_column
    from sapling_jax.io import read_cloud, write_cloud
    from sapling_jax.traits.compare import crop

    col = run.cfg.get("tls_column") or {}
    half, height = float(col.get("half_width_m", 0.8)), float(col.get("height_m", 2.5))
    centre = [float(c) for c in np.asarray(centre_M1, float)[:2]]
    column = run.out / "map" / "tls_column" / sapling_id

    def cut(where: Path) -> dict:
        cloud = read_cloud(tls)
        cloud = cloud.select(np.all(np.isfinite(cloud.xyz), axis=1))
        try:
            box = reference_column(cloud.xyz, centre, half, height)
        except ValueError as err:
            raise InputError(tls, str(err)) from None
        inside = crop(cloud, box)
        write_cloud(where / "tls.ply", inside)
        return {"source": str(tls), "box": box, "n_points": len(inside)}

    key = config_key({"tls": fingerprint([tls]), "centre_xy": centre, "half_width_m": half, "height_m": height})
    run.outcomes.append(run_cached("tls_column", column, key, cut, force=run.force, log=log.info))
    folder = run.out / "map" / "tls_traits" / sapling_id
    args, inputs = [f"cloud={column / 'tls.ply'}", f"name={sapling_id}-tls"], []
    if lidar_map is not None and lidar_map.exists():
        args, inputs = [*args, f"ground={lidar_map}", f"centre_xy=[{centre[0]!r},{centre[1]!r}]"], [lidar_map]
    res = run.stage("traits", folder, args, upstream=[key], inputs=inputs)
    return folder / "traits.json", res.key


def sapling(run: PlotRun, plot: Path, dome: dict, merged: dict, centre_M1=None) -> dict:
    """Level 1 for one sapling and session: sfm → train → eval → export → traits (→ compare with TLS).

    ``centre_M1`` is the sapling's centre shared by its sessions (default: this dome's centre); the TLS
    traits are measured about it once. A stage that fails is recorded in ``run.failures``; what finished
    before it is still returned (and reported), so a failed export does not hide the sapling's novel-view
    metrics.
    """
    sid, session = str(dome["sapling_id"]), str(dome["session"])
    root = run.out / "saplings" / sid / session
    truth = nearest_truth(plot, dome.get("centre_M"), merged.get("T_M1_W"))
    result = {"sapling_id": sid, "session": session, "dir": root, "cloud": root / "export" / "cloud.ply",
              "centre_M1": dome.get("centre_M"), "truth_id": None if truth is None else truth["id"], "keys": {}}

    def chain() -> None:
        sfm_args = [f"domes={merged['domes_json']}", f"dome={sid}", f"session={session}", f"plot={plot}",
                    f"mode={run.cfg.sfm_mode}"]
        if merged.get("trajectories", {}).get(session):
            sfm_args.append(f"trajectory={merged['trajectories'][session]}")
        if merged.get("georef_json"):
            sfm_args.append(f"georef_json={merged['georef_json']}")
        sfm = run.stage("sfm", root / "sfm", sfm_args, upstream=[merged["key"]])
        result["sfm"] = read_json(root / "sfm" / "sfm.json")
        train_args = [f"data.path={root / 'sfm' / 'transforms.json'}"]
        if merged.get("trajectories", {}).get(session):  # the session's LiDAR beams, in M1 (nerf.lidar.*)
            train_args += [f"nerf.lidar.session={plot / 'sessions' / session}",
                           f"nerf.lidar.trajectory={merged['trajectories'][session]}"]
        nerf = run.stage("train", root / "nerf", train_args, upstream=[sfm.key])
        ev = run.stage("eval", root / "eval", [f"run={root / 'nerf'}"], upstream=[nerf.key])
        result["metrics"] = read_json(root / "eval" / "metrics.json")
        ex_args = [f"run={root / 'nerf'}", f"earth={bool(merged.get('georef_json'))}"]
        lidar_map = Path(merged["dir"]) / "merged_map.ply"
        if lidar_map.exists():  # the LiDAR map's ground: no density under it, heights above it
            ex_args.append(f"ground={lidar_map}")
        ex = run.stage("export", root / "export", ex_args, upstream=[nerf.key, merged["key"]])
        result["export"] = read_json(root / "export" / "export.json")
        cloud = result["cloud"]
        tr_args = [f"cloud={cloud}", f"name={sid}-{session}"]
        if result["export"].get("ground_z") is not None:
            tr_args.append(f"traits.ground_z={result['export']['ground_z']}")
        tr = run.stage("traits", root / "traits", tr_args, upstream=[ex.key])
        result["traits"], result["keys"] = read_json(root / "traits" / "traits.json"), {"traits": tr.key,
                                                                                          "eval": ev.key}
        result["traits_dir"] = root / "traits"
        tls = tls_reference(run, plot, sid, result["truth_id"], merged)
        if tls is not None and bool(run.cfg.get("compare_tls", True)):
            centre = dome.get("centre_M") if centre_M1 is None else centre_M1
            ref_traits, ref_key = tls_traits(run, sid, tls, centre, lidar_map)
            # the cloud's traits are the traits stage's: compare's box (the cloud's bounds + margin) holds all of it
            run.stage("compare", root / "compare_tls", [f"cloud={cloud}", f"reference={tls}", f"name={sid}-{session}",
                                                        f"cloud_traits={root / 'traits' / 'traits.json'}",
                                                        f"reference_traits={ref_traits}"],
                      upstream=[ex.key, tr.key, ref_key], inputs=[tls])
            result["compare"], result["tls"] = read_json(root / "compare_tls" / "compare.json"), tls

    run.attempt(f"sapling {sid} / {session}", chain)
    return result


def changes(run: PlotRun, per_sapling: dict) -> dict:
    """Across sessions: each sapling's consecutive session pairs through ``change``, reusing the traits stage's
    skeletons and leaf/wood split of both clouds (``before_traits=`` / ``after_traits=``) instead of measuring
    them again, with each session's registered cameras (``before_views=`` / ``after_views=``)."""
    out = {}
    by_id: dict[str, list[str]] = {}
    for (sid, session), res in per_sapling.items():
        if "traits" in res:
            by_id.setdefault(sid, []).append(session)
    for sid, sessions in by_id.items():
        sessions = sorted(sessions)
        for a, b in zip(sessions, sessions[1:]):
            ra, rb = per_sapling[(sid, a)], per_sapling[(sid, b)]
            folder = run.out / "saplings" / sid / f"change_{a}__{b}"
            args = [f"before={ra['cloud']}", f"after={rb['cloud']}", f"name={sid}-{a}-{b}",
                    f"before_traits={ra['traits_dir']}", f"after_traits={rb['traits_dir']}"]
            for side, r in (("before", ra), ("after", rb)):  # a part the other session's cameras missed is unobserved
                if (Path(r["dir"]) / "sfm" / "transforms.json").exists():
                    args.append(f"{side}_views={Path(r['dir']) / 'sfm' / 'transforms.json'}")
            res = run.attempt(f"change {sid} {a}→{b}", lambda f=folder, args=args, ra=ra, rb=rb: run.stage(
                "change", f, args, upstream=[ra["keys"]["traits"], rb["keys"]["traits"]]))
            if res is not None:
                out[(sid, a, b)] = {**read_json(folder / "change.json"), "dir": folder}
    return out


def nearest_truth(plot: Path, centre_M1: np.ndarray, T_M1_W: np.ndarray | None, max_m: float = 1.0) -> dict | None:
    """The ground-truth sapling (synthetic worlds) nearest a dome centre, when within ``max_m``."""
    world = plot / "ground_truth" / "world.json"
    if T_M1_W is None or not world.exists():
        return None
    saplings = read_json(world).get("saplings", [])
    if not saplings:
        return None
    T_W_M1 = np.linalg.inv(T_M1_W)
    c_W = T_W_M1[:3, :3] @ np.asarray(centre_M1, float) + T_W_M1[:3, 3]
    pos = np.array([s["position_W"] for s in saplings], float)
    d = np.linalg.norm(pos[:, :2] - c_W[:2], axis=1)
    i = int(np.argmin(d))
    return saplings[i] if d[i] <= max_m else None


def merge(run: PlotRun, sessions, georefs: dict) -> dict:
    """Level 2: every session in ``M1`` (the merge stage also writes each session's full-rate SLAM
    trajectory in ``M1``, which the dome images are associated against) and ``T_E_M1``."""
    folder = run.out / "map" / "merge"
    inputs = [d / "slam_poses.csv" for _, d in sessions]
    all_gnss = bool(georefs) and len(georefs) == len(sessions)  # one T_E_M1 from every session's fixes
    res = run.stage("merge", folder, [f"sessions=[{','.join(str(d) for _, d in sessions)}]",
                                      f"georef_map={all_gnss}"], inputs=inputs)
    summary = read_json(folder / "merge.json")
    out = {"key": res.key, "dir": folder, "summary": summary,
           "T_M1_Mk": {k: np.asarray(v, float) for k, v in summary["T_M1_Mk"].items()},
           "trajectories": {n: folder / "trajectories" / f"{n}.csv" for n, _ in sessions}}
    if (folder / "merged_georef.json").exists():
        out["georef_json"] = folder / "merged_georef.json"
        out["T_E_M1"] = np.asarray(summary["T_E_M1"], float)
        out["epsg"] = summary.get("epsg")
    elif sessions[0][0] in georefs:  # M1 is session 1's map: its own T_E_M is T_E_M1
        g = georefs[sessions[0][0]]
        out["georef_json"], out["T_E_M1"], out["epsg"] = g["dir"] / "georef.json", np.asarray(g["T_E_M"]), g["epsg"]
    world = Path(run.cfg.plot) / "ground_truth" / "world.json"
    if world.exists():  # synthetic: truth of M1, for reporting and TLS placement only
        out["T_M1_W"] = np.asarray(read_json(world)["sessions"][sessions[0][0]]["T_M_W"], float)
    return out


def link_domes(found: list[dict], radius_m: float) -> list[dict]:
    """One id per sapling across sessions: dome centres (in ``M1``) closer than ``radius_m`` are the same
    sapling. Ids ``s01, s02, …`` in order of first appearance; the detector's own id is kept as ``dome_id``."""
    centres: list[np.ndarray] = []
    linked = []
    for d in sorted(found, key=lambda d: (str(d["session"]), int(d["t_start_ns"]))):
        c = np.asarray(d["centre_M"], float)
        dist = [np.linalg.norm(c[:2] - k[:2]) for k in centres]
        if dist and min(dist) <= radius_m:
            i = int(np.argmin(dist))
        else:
            centres.append(c)
            i = len(centres) - 1
        linked.append({**d, "dome_id": d["sapling_id"], "sapling_id": f"s{i + 1:02d}"})
    return linked


def domes(run: PlotRun, sessions, merged: dict) -> list[dict]:
    """Dome windows of every sapling and session, centres in ``M1`` (and ``E``)."""
    folder = run.out / "map" / "domes"
    args = [f"sessions=[{','.join(str(d) for _, d in sessions)}]", f"merge={merged['dir']}"]
    if merged.get("georef_json"):
        args.append(f"georef_json={merged['georef_json']}")
    if run.cfg.get("sapling_positions"):
        args.append(f"saplings={run.cfg.sapling_positions}")
    res = run.stage("domes", folder, args, upstream=[merged["key"]])
    summary = read_json(folder / "domes.json")
    if not summary["domes"]:
        raise InputError(folder / "domes.json", "no dome found in any session")
    found = [{**d, "epsg": summary.get("epsg")} for d in summary["domes"]]
    if summary.get("mode") == "auto":
        found = link_domes(found, float(run.cfg.get("link_radius_m", 1.0)))
    # the sfm stage reads the dome windows by (sapling id, session) from this file
    linked = run.out / "map" / "saplings"

    def write_linked(where: Path) -> dict:
        write_json(where / "domes.json", {**summary, "domes": found})
        return {"n_domes": len(found), "n_saplings": len({d["sapling_id"] for d in found})}

    run.outcomes.append(run_cached("link_domes", linked, res.key, write_linked, force=run.force, log=log.info))
    merged["domes_json"] = linked / "domes.json"
    return found
