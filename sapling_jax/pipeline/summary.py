"""What a plot run hands to people: the paper's tables, ``saplings.geojson`` and ``report.html``.

Reads only the stages' JSON summaries and points at their PNGs; computes no geometry.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from sapling_jax.io import write_json
from sapling_jax.pipeline.report import Section, write_report
from sapling_jax.pipeline.run import PlotRun, read_json
from sapling_jax.pipeline.tables import nvs_table, traits_table, write_table

log = logging.getLogger("sapling_jax.run")

TRAIT_KEYS = ("height_m", "lwr", "bifurcations_deg3", "bifurcations_sum", "n_points")


def _truth_traits(plot: Path, res: dict) -> dict | None:
    """Ground-truth traits of the synthetic sapling behind a dome, in the season of its session."""
    if res.get("truth_id") is None:
        return None
    world = read_json(plot / "ground_truth" / "world.json")
    season = world.get("sessions", {}).get(res["session"], {}).get("season")
    path = plot / "ground_truth" / "saplings" / res["truth_id"] / str(season) / "traits.json"
    return read_json(path) if path.exists() else None


def _group_height(res: dict) -> tuple[float | None, str | None]:
    """The height that puts a sapling in a size group: the TLS cloud's when there is one (the paper's
    reference; a NeRF cloud's height carries its floaters), else the NeRF cloud's."""
    ref = ((res.get("compare") or {}).get("traits") or {}).get("height_m") or {}
    if isinstance(ref, dict) and ref.get("reference") is not None:
        return ref["reference"], "tls"
    h = (res.get("traits") or {}).get("height_m")
    return h, ("nerf" if h is not None else None)


def table_rows(plot: Path, per_sapling: dict) -> tuple[list[dict], list[dict]]:
    nvs, traits = [], []
    for (sid, session), res in sorted(per_sapling.items()):
        m, t = res.get("metrics", {}), res.get("traits", {})
        if m:
            h, source = _group_height(res)
            nvs.append(dict(sapling=sid, session=session, height_m=h, height_source=source, psnr=m.get("psnr"),
                            ssim=m.get("ssim"), lpips=m.get("lpips"), n_test=len(m.get("per_image", []))))
        if t:
            traits.append(dict(sapling=sid, session=session, source="nerf", **{k: t.get(k) for k in TRAIT_KEYS}))
        if "compare" in res and isinstance(res["compare"].get("traits"), dict):
            ref = {k: (v or {}).get("reference") for k, v in res["compare"]["traits"].items()}
            traits.append(dict(sapling=sid, session=session, source="tls", **{k: ref.get(k) for k in TRAIT_KEYS}))
        truth = _truth_traits(plot, res)
        if truth is not None:
            traits.append(dict(sapling=sid, session=session, source="truth",
                               **{k: truth.get(k) for k in TRAIT_KEYS if k != "n_points"}))
    return nvs, traits


def saplings_geojson(domes: list[dict], per_sapling: dict) -> dict:
    """RFC 7946 points (lon, lat) for every sapling dome, with its traits and metrics as properties."""
    from sapling_jax.georef.projection import make_projection

    feats = []
    for d in domes:
        if d.get("centre_E") is None or d.get("epsg") is None:
            continue
        lat, lon, _ = make_projection([0.0], [0.0], epsg=int(d["epsg"])).inverse(np.asarray(d["centre_E"], float))
        lonlat = (lon[0], lat[0])
        res = per_sapling.get((str(d["sapling_id"]), str(d["session"])), {})
        t, m = res.get("traits", {}), res.get("metrics", {})
        feats.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": [float(lonlat[0]),
                                                                                       float(lonlat[1])]},
                      "properties": {"sapling_id": str(d["sapling_id"]), "session": str(d["session"]),
                                     "epsg": d.get("epsg"), "centre_E": d.get("centre_E"),
                                     **{k: t.get(k) for k in TRAIT_KEYS},
                                     **{k: m.get(k) for k in ("psnr", "ssim", "lpips")}}})
    return {"type": "FeatureCollection", "features": feats}


def _pngs(folder: Path, pattern: str = "*.png") -> list[Path]:
    return sorted(Path(folder).glob(pattern)) if Path(folder).is_dir() else []


def write_outputs(run: PlotRun, plot: Path, sessions, merged: dict, georefs: dict, domes: list[dict],
                  per_sapling: dict, changes: dict) -> dict:
    """Tables (CSV/MD/TeX), ``saplings.geojson`` and ``report/report.html``; returns the table paths."""
    report = run.out / "report"
    nvs_rows, trait_rows = table_rows(plot, per_sapling)
    lpips_net = next((r["metrics"].get("lpips_net") for r in per_sapling.values() if "metrics" in r), "alex")
    t_nvs, t_traits = nvs_table(nvs_rows, lpips_net), traits_table(trait_rows)
    paths = {"table_nvs": write_table(t_nvs, report / "table_nvs"),
             "table_traits": write_table(t_traits, report / "table_traits")}
    write_json(run.out / "saplings.geojson", saplings_geojson(domes, per_sapling))

    sections = [Section("Plot", text=f"{len(sessions)} session(s), {len(domes)} dome(s) found, "
                                     f"{len(per_sapling)} sapling reconstruction(s), {len(run.failures)} failure(s).",
                        images=[(p, p.stem) for p in _pngs(run.out / "map" / "merge")]
                        + [(p, f"georef {g}") for g in georefs for p in _pngs(run.out / "map" / "georef" / g)]
                        + [(p, p.stem) for p in _pngs(run.out / "map" / "domes")]),
                Section("Novel-view synthesis (paper Table II)", tables=[t_nvs]),
                Section("Traits (paper Table I)", tables=[t_traits])]
    for (sid, session), res in sorted(per_sapling.items()):
        root = res["dir"]
        imgs = ([(p, f"render {p.stem}") for p in _pngs(root / "eval" / "renders")[:3]]
                + [(p, p.stem) for p in _pngs(root / "traits")]
                + [(p, "SfM vs SLAM cameras") for p in _pngs(root / "sfm")]
                + [(p, "vs TLS") for p in _pngs(root / "compare_tls")])
        sfm = res.get("sfm", {})
        sections.append(Section(f"Sapling {sid} — {session}", images=imgs,
                                text=f"registered {sfm.get('n_registered')}/{sfm.get('n_images')} images, "
                                     f"alignment RMSE {sfm.get('align_rmse_m')} m, "
                                     f"{res.get('export', {}).get('n_points', 'no')} points exported"))
    for (sid, a, b), ch in sorted(changes.items()):
        sections.append(Section(f"Change {sid}: {a} → {b}", images=[(p, p.stem) for p in _pngs(ch["dir"])]))
    if run.failures:
        sections.append(Section("Failures", text="; ".join(f"{f['what']}: {f['error']}" for f in run.failures)))
    write_report(report / "report.html", f"sapling-jax report — {plot.name}", sections, meta=str(plot))
    return paths
