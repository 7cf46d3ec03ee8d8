"""``sapling-jax domes sessions=[DIR,…] out=DIR [merge=DIR] [georef_json=PATH] [saplings=PATH]``: dome windows.

Per session, the sub-trajectory ``y_ij`` around each sapling — at given positions (``saplings=``: a JSON
list of ``{"id", "position_M": [x, y, z]}`` in the trajectory frame, or ``"position_E"`` with
``georef_json=``) or found automatically. With ``merge=`` the trajectories are the sessions' poses in ``M1``
written by the merge (``trajectories/<session>.csv``) and the centres are in ``M1``; ``georef_json=`` (a
``georef.json`` / ``merged_georef.json``) adds ``centre_E`` and the EPSG. Writes ``domes.json`` and
``domes.png``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from sapling_jax.geometry import se3_inverse
from sapling_jax.io import InputError, read_session, read_trajectory, write_figure, write_json
from sapling_jax.pipeline.app import stage_app, to_container
from sapling_jax.slam.domes import DomeConfig, find_domes
from sapling_jax.slam.plot import domes_top_view


def _read_json(path: Path, what: str):
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError(path, f"{what} not found") from None
    except json.JSONDecodeError as err:
        raise InputError(path, f"{what} is not valid JSON: {err.msg}", err.lineno) from None


def sapling_positions(path: Path, T_E_M: np.ndarray | None) -> dict[str, np.ndarray]:
    """``{id: position in the trajectory frame}`` from ``saplings=`` (``position_M`` or ``position_E``)."""
    out = {}
    for k, entry in enumerate(_read_json(path, "sapling list")):
        if "id" not in entry:
            raise InputError(path, f"entry {k} has no 'id'")
        if "position_M" in entry:
            out[str(entry["id"])] = np.asarray(entry["position_M"], np.float64)
        elif "position_E" in entry:
            if T_E_M is None:
                raise InputError(path, f"sapling {entry['id']} is given in E: pass georef_json=georef.json for T_E_M")
            p = se3_inverse(T_E_M) @ np.r_[np.asarray(entry["position_E"], np.float64), 1.0]
            out[str(entry["id"])] = p[:3]
        else:
            raise InputError(path, f"sapling {entry['id']}: neither 'position_M' nor 'position_E'")
        if out[str(entry["id"])].shape != (3,) or not np.isfinite(out[str(entry["id"])]).all():
            raise InputError(path, f"sapling {entry['id']}: position must be 3 finite numbers")
    return out


def run(cfg: DictConfig, out: Path) -> dict:
    dirs = [Path(p) for p in (cfg.sessions if not isinstance(cfg.sessions, str) else [cfg.sessions])]
    sessions = [read_session(d) for d in dirs]
    geo = _read_json(Path(cfg.georef_json), "georef summary") if cfg.get("georef_json") else None
    T_E_M = None if geo is None else np.asarray(geo.get("T_E_M1", geo.get("T_E_M")), np.float64)
    trajectories = {s.name: s.trajectory for s in sessions}
    frame = "session map frames"
    if cfg.get("merge"):
        names = _read_json(Path(cfg.merge) / "merge.json", "merge summary")["sessions"]
        for s in sessions:
            if s.name not in names:
                raise InputError(Path(cfg.merge) / "merge.json", f"session {s.name} is not in this merge {names}")
            trajectories[s.name] = read_trajectory(Path(cfg.merge) / "trajectories" / f"{s.name}.csv", "vilens")
        frame = "M1"
    positions = sapling_positions(Path(cfg.saplings), T_E_M) if cfg.get("saplings") else None
    dcfg = DomeConfig(**to_container(cfg.domes))
    domes = []
    for s in sessions:
        # a single session's georef.json holds T_E_M of that session's map; a merged one, of M1 for all
        T = T_E_M if frame == "M1" or geo is None or geo.get("session") in (None, s.name) else None
        domes += find_domes(trajectories[s.name], s.calibration, s.images, positions, dcfg, T, s.name)
    summary = {"frame": frame, "epsg": None if geo is None else geo.get("epsg"), "n_domes": len(domes),
               "mode": "given" if positions is not None else "auto", "domes": [d.summary() for d in domes],
               "config": to_container(cfg.domes)}
    fig = domes_top_view(trajectories, domes)
    out.mkdir(parents=True, exist_ok=True)
    write_figure(out / "domes.png", fig)
    write_json(out / "domes.json", summary)
    return summary


main = stage_app("domes")(run)

if __name__ == "__main__":
    main()
