"""``sapling-jax export run=DIR out=DIR``: the trained field as a metric point cloud ``S_ij``.

Writes ``cloud.ply`` in the run's map frame (re-centring offset added back; ``method`` = density
sampling in the sapling box, depth back-projection from the training views — kept where ``multiview.min_views``
other views see a surface at the same depth — or both; then statistical outliers and the pieces floating wholly
above the crown, ``floaters_above_eps``, and above the ground every piece not joined to the sapling at the box
centre, ``sapling_component``, are removed), optionally
``cloud_earth.ply`` via ``T_E_frame``, and ``export.json`` (``n_points, bbox, frame, epsg``, …). With
``ground=MAP`` (a LiDAR map in the run's frame) the points under its ground are dropped first and
``ground_z`` under the sapling is recorded (the pipeline measures the height above it): the plane through the
map's ground returns around the stem base, read at the stem (:func:`sapling_jax.geometry.ground.local_ground`;
the lower envelope that crops the floaters lies 2σ + slope × 1.5 cells under the ground).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from sapling_jax.geometry.ground import GroundGrid, ground_at_stem, ground_grid
from sapling_jax.io import Cloud, InputError, read_map_near, write_cloud, write_json
from sapling_jax.nerf.data import scaled_frames
from sapling_jax.nerf.export import (
    density_cloud,
    depth_cloud,
    drop_below_ground,
    isolate_sapling,
    remove_outliers,
    to_frame,
)
from sapling_jax.nerf.trained import TrainedField, load_trained


def export_cloud(tf: TrainedField, cfg: DictConfig, frames_train=None, ground: GroundGrid | None = None) -> Cloud:
    """The cloud in local coordinates by ``cfg.method``, outliers, the points under the ``ground`` (local
    coordinates too; ``ground_tol``), the pieces floating above the crown (``floaters_above_eps``) and the
    above-ground pieces not joined to the sapling (``sapling_component``) removed."""
    parts = []
    if cfg.method in ("density", "both"):
        parts.append(density_cloud(tf.model, tf.params, tf.grid, tf.scene, float(cfg.voxel),
                                   float(cfg.opacity_threshold), bool(cfg.jitter), int(cfg.seed)))
    if cfg.method in ("depth", "both"):
        if str(cfg.get("depth", "median")) not in ("median", "mean", "normalised"):
            raise InputError(None, f"unknown export depth {cfg.depth!r} (median | mean | normalised)")
        if frames_train is None:
            raise InputError(None, "method=depth needs the training frames (data=)")
        mv = cfg.get("multiview") or {}
        c = depth_cloud(tf.model, tf.params, tf.grid, tf.scene, frames_train, float(cfg.acc_threshold),
                        int(cfg.depth_stride), median=str(cfg.get("depth", "median")) != "mean",
                        normalised=str(cfg.get("depth", "median")) == "normalised",
                        min_views=int(mv.get("min_views", 0)), tol=float(mv.get("tol", 0.01)),
                        window=int(mv.get("window", 1)), min_exit_gap=float(cfg.get("background_exit_gap", 0.0)),
                        max_see_through=float(mv.get("max_see_through", 1.0)))
        parts.append(c)
    if not parts:
        raise InputError(None, f"unknown export method {cfg.method!r} (density | depth | both)")
    xyz = np.concatenate([p.xyz for p in parts])
    rgb = np.concatenate([p.rgb for p in parts])
    with_normals = bool(cfg.normals) and all(p.normals is not None for p in parts)
    cloud = Cloud(xyz, rgb, normals=np.concatenate([p.normals for p in parts]) if with_normals else None)
    if ground is not None:
        cloud = drop_below_ground(cloud, ground, float(cfg.get("ground_tol", 0.05)))
    if float(cfg.outliers.std_ratio) > 0:
        cloud = remove_outliers(cloud, int(cfg.outliers.k), float(cfg.outliers.std_ratio))
    sc = cfg.get("sapling_component") or {}
    return isolate_sapling(cloud, np.asarray(tf.scene.aabb, np.float64), ground,
                           float(cfg.get("floaters_above_eps", 0.0)), float(cfg.get("floaters_gap", 0.0)),
                           bool(cfg.get("floaters_box_top", False)), float(sc.get("eps", 0.0)),
                           float(sc.get("axis_radius_m", 0.1)), float(sc.get("ground_band_m", 0.08)),
                           float(cfg.get("ground_cell_m", 0.25)))


def check_settings(cfg: DictConfig) -> None:
    """Refuse settings that would silently switch a filter off or keep nothing, before any work."""
    for key in ("background_exit_gap", "floaters_above_eps", "floaters_gap", "ground_tol"):
        if float(cfg.get(key) or 0.0) < 0.0:
            raise InputError(None, f"export: {key} must be >= 0 (0 = off), got {cfg.get(key)}")
    for key, value in (cfg.get("sapling_component") or {}).items():
        if key not in ("eps", "axis_radius_m", "ground_band_m"):
            raise InputError(None, f"export: unknown sapling_component.{key} (eps, axis_radius_m, ground_band_m)")
        if float(value) < 0.0:
            raise InputError(None, f"export: sapling_component.{key} must be >= 0, got {value}")
    see = float(cfg.get("multiview", {}).get("max_see_through", 1.0))
    if not 0.0 < see <= 1.0:
        raise InputError(None, f"export: multiview.max_see_through must be in (0, 1] (1 = off), got {see}")


def map_ground(path: Path, offset: np.ndarray, aabb, cell_m: float) -> tuple[GroundGrid, np.ndarray]:
    """The ground grid under the sapling box (grown by 1 m) from the map cloud at ``path``, and the map points it
    was built from, in local coordinates."""
    aabb = np.asarray(aabb, np.float64)
    near = read_map_near(path, aabb[0, :2], aabb[1, :2], offset)
    return ground_grid(near, cell_m), near


def ground_record(local: Cloud, map_points: np.ndarray, ground: GroundGrid, aabb, offset: np.ndarray,
                  cfg: DictConfig) -> dict:
    """``ground_z`` (frame coordinates) at the exported stem's base (:func:`ground_at_stem`; the box centre where
    no stem is found), how it was found, and the lower envelope's height there for comparison."""
    aabb = np.asarray(aabb, np.float64)
    centre = 0.5 * (aabb[0, :2] + aabb[1, :2])
    sc = cfg.get("sapling_component") or {}
    lg, at_stem = ground_at_stem(local.xyz, map_points, centre, ground, float(sc.get("axis_radius_m", 0.1)),
                                 float(sc.get("ground_band_m", 0.08)))
    at = np.asarray(lg.xy)
    return {"ground_z": lg.z + float(offset[2]), "ground_method": lg.method,
            "ground_at": "stem base" if at_stem else "box centre", "ground_xy": (at + offset[:2]).tolist(),
            "ground_envelope_z": float(ground.height_at(at[None])[0]) + float(offset[2])}


def _app():
    from experiments.train import enable_compile_cache, load_frames, split_frames
    from sapling_jax.pipeline.app import stage_app

    @stage_app("export")
    def run(cfg: DictConfig, out: Path) -> None:
        check_settings(cfg)
        tf = load_trained(cfg.run)
        enable_compile_cache(tf.cfg.train.get("compile_cache"))  # the run's cache: its render shapes
        s = tf.summary
        frames_train = None
        if cfg.method in ("depth", "both"):
            frames = load_frames(cfg.data if cfg.data is not None else tf.cfg.data.path)
            frames_train = scaled_frames(split_frames(frames, int(tf.cfg.data.holdout_every))[0],
                                         int(tf.cfg.data.downscale))
        ground, map_points = None, None
        if cfg.get("ground") is not None:  # a LiDAR map in the run's frame, e.g. the merged map in M1
            ground, map_points = map_ground(Path(cfg.ground), np.asarray(s["offset"], np.float64), tf.scene.aabb,
                             float(cfg.get("ground_cell_m", 0.25)))
        local = export_cloud(tf, cfg, frames_train, ground)
        if len(local) == 0:
            raise InputError(cfg.run, "export found no points above the threshold (undertrained run?)")
        cloud = to_frame(local, np.asarray(s["offset"]))
        write_cloud(out / "cloud.ply", cloud)
        summary = {"n_points": len(cloud), "bbox": [cloud.xyz.min(0), cloud.xyz.max(0)], "frame": s["frame"],
                   "epsg": None, "method": str(cfg.method), "voxel": float(cfg.voxel), "offset": s["offset"],
                   "run": str(cfg.run)}
        if bool(cfg.earth):
            if s.get("T_E_frame") is None:
                raise InputError(cfg.run, "earth=true but the run's frames have no T_E_frame")
            earth = to_frame(local, np.asarray(s["offset"]), np.asarray(s["T_E_frame"]))
            write_cloud(out / "cloud_earth.ply", earth)
            summary.update(epsg=s["epsg"], earth_cloud="cloud_earth.ply",
                           earth_bbox=[earth.xyz.min(0), earth.xyz.max(0)])
        if ground is not None:  # the ground at the stem base (else the box centre), for the height trait
            summary.update(ground=str(cfg.ground), ground_tol=float(cfg.ground_tol),
                           **ground_record(local, map_points, ground, tf.scene.aabb, np.asarray(s["offset"]), cfg))
        write_json(out / "export.json", summary)
        print(f"exported {len(cloud)} points in frame {s['frame'] or '?'} -> {out / 'cloud.ply'}")

    return run


def main() -> None:
    _app()()


if __name__ == "__main__":
    main()
