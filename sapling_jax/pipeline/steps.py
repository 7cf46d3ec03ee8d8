"""The steps of a plot run (see :mod:`sapling_jax.pipeline.run`), level by level.

Each step composes a stage's config, runs it (or reuses its cached folder) and reads back the
stage's JSON summary; nothing here computes geometry itself — that is the stages' job.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from sapling_jax.io import InputError
from sapling_jax.pipeline.run import PlotRun, read_json

log = logging.getLogger("sapling_jax.run")

CLOUD_EXT = (".las", ".laz", ".ply", ".pcd", ".xyz")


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


def _tls_file(plot: Path, sapling_id: str) -> Path | None:
    for folder in (plot / "tls", plot / "ground_truth" / "tls"):
        for ext in CLOUD_EXT:
            p = folder / f"{sapling_id}{ext}"
            if p.exists():
                return p
    return None


def sapling(run: PlotRun, plot: Path, dome: dict, merged: dict) -> dict:
    """Level 1 for one sapling and session: sfm → train → eval → export → traits (→ compare with TLS)."""
    sid, session = str(dome["sapling_id"]), str(dome["session"])
    root = run.out / "saplings" / sid / session
    sfm_args = [f"domes={merged['domes_json']}", f"dome={sid}", f"session={session}", f"plot={plot}",
                f"mode={run.cfg.sfm_mode}"]
    if merged.get("trajectories", {}).get(session):
        sfm_args.append(f"trajectory={merged['trajectories'][session]}")
    if merged.get("georef_json"):
        sfm_args.append(f"georef={merged['georef_json']}")
    sfm = run.stage("sfm", root / "sfm", sfm_args, upstream=[merged["key"]])
    nerf = run.stage("train", root / "nerf", [f"data.path={root / 'sfm' / 'transforms.json'}"], upstream=[sfm.key])
    ev = run.stage("eval", root / "eval", [f"run={root / 'nerf'}"], upstream=[nerf.key])
    ex = run.stage("export", root / "export", [f"run={root / 'nerf'}", f"earth={bool(merged.get('georef_json'))}"],
                   upstream=[nerf.key])
    cloud = root / "export" / "cloud.ply"
    tr = run.stage("traits", root / "traits", [f"cloud={cloud}", f"name={sid}-{session}"], upstream=[ex.key])
    result = {"sapling_id": sid, "session": session, "dir": root, "cloud": cloud, "centre_M1": dome.get("centre_M"),
              "sfm": read_json(root / "sfm" / "sfm.json"), "metrics": read_json(root / "eval" / "metrics.json"),
              "export": read_json(root / "export" / "export.json"),
              "traits": read_json(root / "traits" / "traits.json"), "keys": {"traits": tr.key, "eval": ev.key}}
    tls = _tls_file(plot, sid)
    if tls is not None and bool(run.cfg.get("compare_tls", True)):
        run.stage("compare", root / "compare_tls", [f"cloud={cloud}", f"reference={tls}", f"name={sid}-{session}"],
                  upstream=[ex.key], inputs=[tls])
        result["compare"] = read_json(root / "compare_tls" / "compare.json")
        result["tls"] = tls
    return result


def changes(run: PlotRun, per_sapling: dict) -> dict:
    """Across sessions: each sapling's consecutive session pairs through ``change``."""
    out = {}
    by_id: dict[str, list[str]] = {}
    for sid, session in per_sapling:
        by_id.setdefault(sid, []).append(session)
    for sid, sessions in by_id.items():
        sessions = sorted(sessions)
        for a, b in zip(sessions, sessions[1:]):
            ra, rb = per_sapling[(sid, a)], per_sapling[(sid, b)]
            folder = run.out / "saplings" / sid / f"change_{a}__{b}"
            res = run.attempt(f"change {sid} {a}→{b}", lambda ra=ra, rb=rb, f=folder, a=a, b=b, sid=sid: run.stage(
                "change", f, [f"before={ra['cloud']}", f"after={rb['cloud']}", f"name={sid}-{a}-{b}"],
                upstream=[ra["keys"]["traits"], rb["keys"]["traits"]]))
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
    """Level 2: every session in ``M1`` (one session: ``M1`` is its own map) and ``T_E_M1``.

    Besides the merge stage's keyframe graph this writes each session's full-rate SLAM trajectory
    in ``M1`` (``T_M1_Mk · T_Mk_base(t)``), which the dome images are associated against.
    """
    from sapling_jax.io import read_trajectory, write_trajectory

    folder = run.out / "map" / "merge"
    inputs = [d / "slam_poses.csv" for _, d in sessions]
    all_gnss = bool(georefs) and len(georefs) == len(sessions)  # one T_E_M1 from every session's fixes
    res = run.stage("merge", folder, [f"sessions=[{','.join(str(d) for _, d in sessions)}]",
                                      f"georef={all_gnss}"], inputs=inputs)
    summary = read_json(folder / "merge.json")
    T_M1_Mk = {k: np.asarray(v, float) for k, v in summary["T_M1_Mk"].items()}

    def full_rate(where: Path) -> dict:
        for name, d in sessions:
            traj = read_trajectory(d / "slam_poses.csv", "vilens")
            write_trajectory(where / f"{name}.csv", traj.transformed(T_M1_Mk[name], "M1"), "vilens")
        return {"sessions": [n for n, _ in sessions]}

    from sapling_jax.pipeline.cache import run_cached

    traj_dir = run.out / "map" / "trajectories_M1"
    tr = run_cached("trajectories_M1", traj_dir, res.key, full_rate, force=run.force, log=log.info)
    run.outcomes.append(tr)
    out = {"key": res.key, "dir": folder, "summary": summary, "T_M1_Mk": T_M1_Mk,
           "trajectories": {n: traj_dir / f"{n}.csv" for n, _ in sessions}}
    if (folder / "merged_georef.json").exists():
        out["georef_json"] = folder / "merged_georef.json"
        out["T_E_M1"] = np.asarray(summary["T_E_M1"], float)
        out["epsg"] = summary.get("epsg")
    elif sessions[0][0] in georefs:  # M1 is session 1's map: its own T_E_M is T_E_M1
        g = georefs[sessions[0][0]]
        out["georef_json"], out["T_E_M1"], out["epsg"] = g["dir"] / "georef.json", np.asarray(g["T_E_M"]), g["epsg"]
    world = run.cfg.plot and Path(run.cfg.plot) / "ground_truth" / "world.json"
    if world and world.exists():  # synthetic: truth of M1 for reporting (never used to compute anything)
        first = sessions[0][0]
        out["T_M1_W"] = np.asarray(read_json(world)["sessions"][first]["T_M_W"], float)
    return out


def domes(run: PlotRun, sessions, merged: dict) -> list[dict]:
    """Dome windows of every sapling and session, centres in ``M1`` (and ``E``)."""
    folder = run.out / "map" / "domes"
    args = [f"sessions=[{','.join(str(d) for _, d in sessions)}]", f"merge={merged['dir']}"]
    if merged.get("georef_json"):
        args.append(f"georef={merged['georef_json']}")
    run.stage("domes", folder, args, upstream=[merged["key"]])
    found = read_json(folder / "domes.json")
    found = found["domes"] if isinstance(found, dict) else found
    merged["domes_json"] = folder / "domes.json"
    if not found:
        raise InputError(folder / "domes.json", "no dome found in any session")
    return found
