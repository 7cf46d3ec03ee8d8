"""``sapling-jax merge sessions=[DIR,…] out=DIR``: one pose graph of every session in session 1's frame ``M1``.

Writes ``merged_poses.csv`` (VILENS layout, ids ``1000·k + i``, k = 1 for the first session),
``trajectories/<session>.csv`` (every pose of each session in ``M1``, its own ids), ``merged_map.ply``
(voxel-downsampled), ``merge.json`` (``n_sessions``, ``loops_candidates`` (place recognition between
sessions), ``loops_verified``, ``loops_accepted``, ``loops_rejected``, per-session ``T_M1_Mk`` (its map
frame in ``M1`` at its first keyframe), residuals (``odometry_edges``: the odometry mode, ICP steps
accepted, SLAM edges, fallback reasons and per-session fitted scale / rotation-rate bias), timing),
``loops.csv`` (every verified candidate and its verdict; ``sc_distance`` is nan for candidates proposed by
odometry or a verified frame hypothesis) and ``merge.png``; with ``georef_map=true`` also
``merged_georef.json`` (one ``T_E_M1`` from all sessions' GNSS).
Nothing is written until every product has been computed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from sapling_jax.georef import GeorefConfig, fit_T_E_M
from sapling_jax.io import (
    Cloud,
    GnssFixes,
    InputError,
    Trajectory,
    read_session,
    write_cloud,
    write_figure,
    write_json,
    write_text,
    write_trajectory,
)
from sapling_jax.pipeline.app import stage_app, to_container
from sapling_jax.slam.keyframes import from_session
from sapling_jax.slam.merge import MergeConfig, MergeResult, merge_sessions, merged_map
from sapling_jax.slam.plot import merge_top_view


def loops_csv(res: MergeResult) -> str:
    rows = ["source_id,target_id,source_session,target_session,sc_distance,fitness,icp_rmse_m,accepted,reason"]
    ids = np.concatenate([res.trajectories[n].ids for n in res.names])
    for lp in res.loops:
        reason = lp.reason.replace(",", ";")
        rows.append(f"{ids[lp.s]},{ids[lp.t]},{res.names[res.node_session[lp.s]]},{res.names[res.node_session[lp.t]]},"
                    f"{lp.sc_distance:.4f},{lp.fitness:.4f},{lp.rmse_m:.4f},{int(lp.accepted)},{reason}")
    return "\n".join(rows) + "\n"


def georef_merged(res: MergeResult, sessions: list, cfg: GeorefConfig) -> dict:
    """One ``T_E_M1`` from every session's fixes against its merged keyframes (sessions must not overlap in time)."""
    order = sorted(range(len(sessions)), key=lambda k: res.trajectories[res.names[k]].t_ns[0])
    trajs = [res.trajectories[res.names[k]] for k in order]
    fixes = [sessions[k].gnss for k in order]
    if any(f is None for f in fixes):
        missing = [res.names[k] for k in order if sessions[k].gnss is None]
        raise InputError(sessions[order[0]].root, f"georef_map=true but sessions {missing} have no GNSS")
    for a, b in zip(trajs[:-1], trajs[1:], strict=True):
        if b.t_ns[0] <= a.t_ns[-1]:
            raise InputError(None, "georef_map=true needs sessions that do not overlap in time")
    traj = Trajectory(np.concatenate([t.t_ns for t in trajs]), np.concatenate([t.T for t in trajs]), frame="M1")
    g = GnssFixes(np.concatenate([f.t_ns for f in fixes]), np.concatenate([f.lat_deg for f in fixes]),
                  np.concatenate([f.lon_deg for f in fixes]), np.concatenate([f.alt_m for f in fixes]),
                  alt_ref=fixes[0].alt_ref)
    return fit_T_E_M(traj, g, cfg, source="merged sessions' GNSS").summary()


def run(cfg: DictConfig, out: Path) -> dict:
    dirs = [Path(p) for p in (cfg.sessions if not isinstance(cfg.sessions, str) else [cfg.sessions])]
    mcfg = MergeConfig.from_mapping(cfg.slam).check()
    sessions = [read_session(d) for d in dirs]
    from sapling_jax.io import read_cloud

    scans = [from_session(s, read_cloud) for s in sessions]
    res = merge_sessions(scans, mcfg)
    xyz = merged_map(res, scans, float(cfg.map_voxel_m))
    summary = {**res.summary(), "session_dirs": [str(d) for d in dirs], "frame": "M1",
               "map_points": int(len(xyz)), "config": to_container(cfg.slam)}
    geo = georef_merged(res, sessions, GeorefConfig.from_mapping(cfg.georef_cfg)) if cfg.georef_map else None
    fig = merge_top_view(res, xyz)
    text = loops_csv(res)
    out.mkdir(parents=True, exist_ok=True)
    write_trajectory(out / "merged_poses.csv", res.merged_trajectory(), "vilens")
    for name, traj in res.full_trajectories.items():
        write_trajectory(out / "trajectories" / f"{name}.csv", traj, "vilens")
    write_cloud(out / "merged_map.ply", Cloud(xyz))
    write_text(out / "loops.csv", text)
    write_figure(out / "merge.png", fig)
    if geo is not None:
        write_json(out / "merged_georef.json", geo)
        summary["T_E_M1"], summary["epsg"] = geo["T_E_M"], geo["epsg"]
    write_json(out / "merge.json", summary)
    return summary


main = stage_app("merge")(run)

if __name__ == "__main__":
    main()
