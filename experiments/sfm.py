"""``sapling-jax sfm``: COLMAP on a dome (or any posed capture) + Umeyama Sim(3) into the map frame.

Writes into ``out=``: ``transforms.json`` (map frame, re-centring offset recorded), ``transforms_slam.json``
(the reference/SLAM camera poses ``y_k`` of the images, for ``sapling-jax train coupling=joint``), ``sfm.json``,
``sfm_dome.png``, ``sparse.ply`` (points in the map frame) and ``colmap/`` (the aligned COLMAP model).
See ``configs/sfm.yaml`` for the three modes.
"""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from sapling_jax.io import (
    InputError,
    atomic_dir,
    read_cloud,
    read_session,
    read_trajectory,
    read_transforms_json,
    write_cloud,
    write_figure,
    write_json,
    write_transforms_json,
)
from sapling_jax.pipeline.app import stage_app, to_container
from sapling_jax.sfm import SfmConfig, SfmResult, aligned_reconstruction, run_dome, run_reference, slam_frames
from sapling_jax.sfm.dome import scans_in_map
from sapling_jax.sfm.plot import plot_dome

log = logging.getLogger("sapling_jax.sfm")

IMAGE_EXT = {".jpg", ".jpeg", ".png"}


def _dome_entry(cfg: DictConfig) -> dict:
    """The dome window ``{sapling_id, session, t_start_ns, t_end_ns}`` from ``domes=``/``dome=`` or explicit keys."""
    if cfg.domes is None:
        if cfg.session is None or cfg.t_start_ns is None or cfg.t_end_ns is None:
            raise InputError(None, "give domes=… dome=…, or session=DIR t_start_ns=… t_end_ns=…, "
                                   "or images=DIR reference=transforms.json")
        return {"sapling_id": None, "session": str(cfg.session), "t_start_ns": int(cfg.t_start_ns),
                "t_end_ns": int(cfg.t_end_ns)}
    path = Path(cfg.domes)
    try:
        domes = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(path, f"cannot read domes: {err}") from None
    domes = domes["domes"] if isinstance(domes, dict) and "domes" in domes else domes
    if not isinstance(domes, list) or not domes:
        raise InputError(path, "expected a non-empty list of domes")
    if cfg.dome is None:
        raise InputError(path, f"dome=<sapling_id> needed; ids: {[d.get('sapling_id') for d in domes]}")
    hits = [d for d in domes if str(d.get("sapling_id")) == str(cfg.dome)
            and (cfg.session is None or str(d.get("session")) == str(cfg.session))]
    if not hits and isinstance(cfg.dome, int) and 0 <= cfg.dome < len(domes):
        hits = [domes[cfg.dome]]
    if len(hits) != 1:
        raise InputError(path, f"{len(hits)} domes match dome={cfg.dome} session={cfg.session} (need exactly one)")
    d = hits[0]
    for k in ("session", "t_start_ns", "t_end_ns"):
        if k not in d:
            raise InputError(path, f"dome {cfg.dome} has no {k!r}")
    return d


def _georef(cfg: DictConfig) -> tuple[np.ndarray | None, int | None]:
    if cfg.georef_json is None:
        return None, None
    path = Path(cfg.georef_json)
    try:
        g = json.loads(path.read_text())
        T = g["T_E_M1"] if "T_E_M1" in g else g["T_E_M"]
        return np.asarray(T, dtype=np.float64).reshape(4, 4), int(g["epsg"])
    except (OSError, json.JSONDecodeError, KeyError, ValueError, TypeError) as err:
        raise InputError(path, f"need T_E_M (4x4) and epsg: {err}") from None


def _run_dome(cfg: DictConfig, scfg: SfmConfig, work: Path) -> SfmResult:
    d = _dome_entry(cfg)
    session_dir = Path(d["session"])
    if cfg.domes is not None and not session_dir.is_dir():
        plot = Path(cfg.plot) if cfg.plot is not None else Path(cfg.domes).resolve().parent.parent
        session_dir = plot / "sessions" / str(d["session"])
    session = read_session(session_dir)
    if session.calibration is None:
        raise InputError(session_dir / "calibration.yaml", "missing: the dome needs the rig calibration")
    trajectory = read_trajectory(cfg.trajectory) if cfg.trajectory is not None else session.trajectory
    t0, t1 = int(d["t_start_ns"]), int(d["t_end_ns"])
    images = {}
    for cam, (t_ns, paths) in session.images.items():
        if cfg.cams is not None and cam not in cfg.cams:
            continue
        keep = (np.asarray(t_ns) >= t0) & (np.asarray(t_ns) <= t1)
        if keep.any():
            images[cam] = [p for p, k in zip(paths, keep) if k]
    if not images:
        raise InputError(session_dir / "images", f"no images between {t0} and {t1} ns")
    T_E_M, epsg = _georef(cfg)
    meta = {"sapling_id": d.get("sapling_id"), "session": session.name, "t_start_ns": t0, "t_end_ns": t1}
    centre = cfg.centre
    if centre == "auto" and d.get("centre_M") is not None:
        centre = d["centre_M"]
    if centre not in (None, "auto"):
        centre = np.asarray(list(centre), dtype=np.float64).reshape(3)
    if cfg.mode == "slam":
        t_scan = np.asarray(session.scan_t_ns, np.int64)
        during = np.flatnonzero((t_scan >= t0) & (t_scan <= t1))
        scans = [read_cloud(session.scan_paths[i]).xyz for i in during]
        points = scans_in_map(t_scan[during], scans, trajectory, int(scfg.max_gap_s * 1e9))
        return slam_frames(images, session.calibration, trajectory, scfg, T_E_M, epsg, meta, centre, points)
    return run_dome(images, session.calibration, trajectory, scfg, work, T_E_M, epsg, meta, centre)


def _run_reference(cfg: DictConfig, scfg: SfmConfig, work: Path) -> SfmResult:
    if cfg.images is None or cfg.reference is None:
        raise InputError(cfg.images or cfg.reference,
                         "reference mode needs both images=DIR and reference=transforms.json")
    folder = Path(cfg.images)
    if not folder.is_dir():
        raise InputError(folder, "not a folder of images")
    images = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXT)
    reference = read_transforms_json(cfg.reference)
    if cfg.mode == "slam":
        raise InputError(cfg.reference, "mode=slam needs a dome (SLAM poses), not a reference capture")
    return run_reference(images, reference, scfg, work, where=Path(cfg.reference))


@stage_app("sfm")
def main(cfg: DictConfig, out: Path) -> dict:
    if cfg.mode not in ("colmap", "slam"):
        raise InputError(None, f"mode must be colmap or slam, got {cfg.mode!r}")
    try:  # a bad setting is refused before any image is read
        scfg = SfmConfig.from_dict(to_container(cfg.sfm))
    except (ValueError, TypeError) as err:
        raise InputError(None, f"sfm: {err}") from None
    work = out / "colmap_work"
    reference_mode = cfg.images is not None or cfg.reference is not None
    try:
        res = _run_reference(cfg, scfg, work) if reference_mode else _run_dome(cfg, scfg, work)
    finally:  # the database and raw models are scratch, kept only on request
        if not cfg.keep_work and work.exists():
            shutil.rmtree(work)

    write_transforms_json(out / "transforms.json", res.frames)
    write_transforms_json(out / "transforms_slam.json", res.reference_frames())  # y_k for the joint coupling
    if len(res.points):
        write_cloud(out / "sparse.ply", res.points)
    if res.model is not None and res.model.reconstruction is not None:
        with atomic_dir(out / "colmap") as tmp:
            aligned_reconstruction(res.model.reconstruction, res.S_M_F).write(tmp)
    fig = plot_dome(res, title=str(res.frames.meta.get("sapling_id") or Path(cfg.images or "").name))
    write_figure(out / "sfm_dome.png", fig, dpi=110)
    summary = {**res.stats, "config": to_container(cfg)}
    write_json(out / "sfm.json", summary)  # last: its presence marks a finished stage
    log.info("sfm: %d/%d registered, RMSE %.4g -> %s", res.stats["n_registered"], res.stats["n_images"],
             res.stats["align_rmse_m"], out)
    return summary


if __name__ == "__main__":
    main()
