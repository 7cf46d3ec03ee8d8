"""``sapling-jax georef session=DIR [epsg=…] out=DIR``: ``T_E_M`` of one session from its GNSS fixes.

Writes ``georef.json`` (``epsg``, ``T_E_M``, ``rmse_m``, ``median_m``, ``n_fixes``, ``n_inliers``,
``yaw_deg``), ``georef_residuals.csv`` (per fix), ``trajectory_E.csv`` (VILENS layout in ``E``),
``trajectory_E.geojson`` (RFC 7946 lon/lat LineString) and ``georef.png``. Everything is computed
before the first file is written, and each file is written atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from sapling_jax.georef import GeorefConfig, GeorefResult, fit_session
from sapling_jax.georef.plot import top_view
from sapling_jax.io import read_session, to_json, write_figure, write_json, write_text, write_trajectory
from sapling_jax.pipeline.app import stage_app, to_container


def residuals_csv(res: GeorefResult) -> str:
    r = res.residuals
    rows = ["fix_index,t_ns,easting,northing,up,fitted_easting,fitted_northing,r_e,r_n,r_m,inlier"]
    for k in range(len(r["fix_index"])):
        g, x, e = r["g"][k], r["x_E"][k], r["r_xy"][k]
        rows.append(f"{int(r['fix_index'][k])},{int(r['t_ns'][k])},{g[0]:.4f},{g[1]:.4f},{g[2]:.4f},{x[0]:.4f},"
                    f"{x[1]:.4f},{e[0]:.4f},{e[1]:.4f},{np.hypot(*e):.4f},{int(r['inlier'][k])}")
    return "\n".join(rows) + "\n"


def geojson(res: GeorefResult) -> dict:
    """RFC 7946 Feature: the trajectory as a lon/lat LineString (WGS84), with the EPSG of ``E`` as a property."""
    lat, lon, alt = res.projection.inverse(res.trajectory_E.positions)
    coords = [[round(float(a), 9), round(float(b), 9), round(float(c), 3)]
              for a, b, c in zip(lon, lat, alt, strict=True)]
    return {"type": "FeatureCollection", "features": [{
        "type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
        "properties": {"session": res.meta.get("session"), "epsg": res.epsg, "crs_of_E": res.projection.name,
                       "t_start_ns": int(res.trajectory_E.t_ns[0]), "t_end_ns": int(res.trajectory_E.t_ns[-1])}}]}


def run(cfg: DictConfig, out: Path) -> dict:
    gcfg = GeorefConfig.from_mapping(cfg.georef)
    if cfg.get("epsg") is not None:
        gcfg.epsg = cfg.epsg
    session = read_session(Path(cfg.session))
    res = fit_session(session, gcfg)
    summary = {**res.summary(), "session_dir": str(cfg.session), "config": to_container(cfg.georef)}
    # Build every product first; only then write (each atomically), so a failure leaves nothing behind.
    products = {"csv": residuals_csv(res), "geojson": to_json(geojson(res)) + "\n", "fig": top_view(res)}
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "georef_residuals.csv", products["csv"])
    write_trajectory(out / "trajectory_E.csv", res.trajectory_E, "vilens")
    write_text(out / "trajectory_E.geojson", products["geojson"])
    write_figure(out / "georef.png", products["fig"])
    write_json(out / "georef.json", summary)
    return summary


main = stage_app("georef")(run)

if __name__ == "__main__":
    main()
