"""``sapling-jax traits cloud=PATH out=DIR``: height, skeleton, bifurcations, leaf/wood, LWR, leaf profile.

Writes into ``out=``: ``traits.json`` and, with ``<name>`` the cloud's stem, the files of the paper's own
pipeline: ``skeleton-<name>.pcd`` (accurate skeleton nodes, with the tree as an int32 ``parent`` field, −1 at
the root: what ``change before_traits=DIR`` reads back), ``topology-<name>.ply`` (vertex + edge
``vertex1/vertex2``), ``leaf-nodes-<name>.pcd`` (tips of the over-skeleton), ``leaf-region-<name>.pcd``,
``rest-region-<name>.pcd``, ``leaf-density-kde-<name>.png`` and ``traits-<name>.png`` (skeleton, leaf, wood); and
``point-classes-<name>.npy`` (int8 per finite point of the cloud: 0 wood, 1 leaf, 2 ground), which ``change`` reads
back to match skeletons against the other session's wood.

Height is measured above ``traits.ground_z`` where given (the pipeline passes the NeRF export's), else with
``ground=MAP`` (a LiDAR map in the cloud's frame) above the map's ground at the cloud's stem
(:func:`sapling_jax.geometry.ground.ground_at_stem`, looked for about ``centre_xy``, default the cloud's box
centre), else above the cloud's lowest point.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import open3d as o3d
from omegaconf import DictConfig

from sapling_jax.geometry.ground import ground_at_stem
from sapling_jax.io import (
    Cloud,
    InputError,
    atomic_path,
    read_cloud,
    read_map_near,
    write_cloud,
    write_figure,
    write_json,
)
from sapling_jax.pipeline.app import stage_app, to_container
from sapling_jax.traits.change import DELTA_KEYS, SessionTraits
from sapling_jax.traits.measure import Traits, measure_traits
from sapling_jax.traits.plots import kde_figure, three_panel_figure
from sapling_jax.traits.topology import TreeGraph

log = logging.getLogger("sapling_jax.traits")
WOOD, LEAF, OTHER = 0, 1, 2


def measure_file(path: Path, cfg: dict, name: str, progress: bool = False) -> tuple[Cloud, Traits]:
    """Read ``path`` and measure its traits; returns its finite points (what the traits index) and the
    traits. InputError names the file."""
    cloud = read_cloud(path)
    try:
        traits = measure_traits(cloud, cfg, name=name, progress=progress)
    except InputError as err:
        raise InputError(path, err.problem) from None
    return cloud.select(np.all(np.isfinite(cloud.xyz), axis=1)), traits


def write_traits(out: Path, cloud: Cloud, traits: Traits, extra: dict | None = None) -> dict:
    """All trait products of one cloud (its finite points, as ``measure_file`` returns) into ``out``."""
    name, off = traits.name, traits.offset
    acc, lw = traits.accurate, traits.leaf_wood
    write_cloud(out / f"skeleton-{name}.pcd",
                Cloud(acc.tree.nodes + off, fields={"parent": acc.tree.parent.astype(np.int32)}))
    lines = o3d.geometry.LineSet(o3d.utility.Vector3dVector(acc.topology.nodes + off),
                                 o3d.utility.Vector2iVector(acc.topology.edges.astype(np.int32)))
    with atomic_path(out / f"topology-{name}.ply") as tmp:
        if not o3d.io.write_line_set(str(tmp), lines, write_ascii=False):
            raise OSError(f"open3d could not write {tmp}")
    write_cloud(out / f"leaf-nodes-{name}.pcd", Cloud(lw.tips + off))
    write_cloud(out / f"leaf-region-{name}.pcd", cloud.select(lw.leaf))
    write_cloud(out / f"rest-region-{name}.pcd", cloud.select(~lw.leaf))
    with atomic_path(out / f"point-classes-{name}.npy") as tmp:
        np.save(tmp, point_classes(lw.leaf, lw.other), allow_pickle=False)
    xyz = cloud.xyz
    for fname, fig in ((f"leaf-density-kde-{name}.png", kde_figure(traits.profile, name)),
                       (f"traits-{name}.png", three_panel_figure(xyz, acc.topology.nodes + off,
                                                                 acc.topology.edges, lw.leaf, name))):
        write_figure(out / fname, fig)
    summary = {**traits.summary(), **(extra or {})}
    write_json(out / "traits.json", summary)
    return summary


def point_classes(leaf: np.ndarray, other: np.ndarray | None) -> np.ndarray:
    """Per finite point: ``WOOD`` (0), ``LEAF`` (1) or ``OTHER`` (2, ground), int8."""
    classes = np.where(leaf, LEAF, WOOD).astype(np.int8)
    if other is not None:
        classes[other] = OTHER
    return classes


def read_wood(path: Path, n_points: int) -> np.ndarray | None:
    """The wood mask from ``point-classes-<name>.npy``; None where the file is absent (traits written before it
    existed: change then tests presence against all points)."""
    if not path.exists():
        log.warning("%s: no per-point classes; change matches against all points, not the wood", path)
        return None
    try:
        classes = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise InputError(path, f"cannot read the per-point classes: {err}") from None
    if classes.shape != (n_points,) or not np.isin(classes, (WOOD, LEAF, OTHER)).all():
        raise InputError(path, f"not {n_points} point classes in {{0, 1, 2}} (shape {classes.shape})")
    return classes == WOOD


def read_traits(folder: Path, n_points: int | None = None) -> SessionTraits:
    """The traits stage's result in ``folder`` (``traits.json``, ``skeleton-<name>.pcd`` with its ``parent``
    field, ``point-classes-<name>.npy``) as :class:`SessionTraits`; ``n_points``: the finite points of the cloud
    they must belong to. InputError names the file and the problem."""
    folder = Path(folder)
    path = folder / "traits.json"
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(path, f"cannot read the traits stage's record: {err}") from None
    missing = [k for k in (*DELTA_KEYS, "name", "ground_z", "profile", "n_points") if k not in record]
    if missing:
        raise InputError(path, f"not a traits.json record: no {', '.join(missing)}")
    if n_points is not None and int(record["n_points"]) != n_points:
        raise InputError(path, f"measured on {record['n_points']} points but the cloud has {n_points} finite "
                               f"points: not the traits of this cloud ({record.get('cloud', '?')})")
    skel_path = folder / f"skeleton-{record['name']}.pcd"
    skel = read_cloud(skel_path)
    parent = skel.fields.get("parent")
    if parent is None:
        raise InputError(skel_path, "no parent field (written before the tree was stored): run traits again")
    parent = np.asarray(parent, dtype=np.int64).reshape(-1)
    roots = np.flatnonzero(parent < 0)
    if len(roots) != 1 or parent.max() >= len(parent):
        raise InputError(skel_path, f"the parent field is not a rooted tree ({len(roots)} roots)")
    prof = record["profile"]
    wood = read_wood(folder / f"point-classes-{record['name']}.npy", int(record["n_points"]))
    return SessionTraits(TreeGraph(skel.xyz, parent, int(roots[0])), float(record["ground_z"]),
                         np.asarray(prof["z_m"], float), np.asarray(prof["density"], float), record, wood)


def map_ground(cloud_path: Path, map_path: Path, centre_xy=None) -> dict:
    """``ground_z`` of the LiDAR map at ``map_path`` under the cloud at ``cloud_path``'s stem (same frame), with
    ``ground_method``, ``ground_at`` and ``ground_xy``: what :func:`ground_at_stem` finds."""
    xyz = read_cloud(cloud_path).xyz
    xyz = xyz[np.all(np.isfinite(xyz), axis=1)]
    if not len(xyz):
        raise InputError(cloud_path, "no finite points")
    if centre_xy is not None:
        try:
            centre_xy = np.asarray(list(centre_xy), np.float64)
        except (TypeError, ValueError):
            centre_xy = None
        if centre_xy is None or centre_xy.shape != (2,) or not np.isfinite(centre_xy).all():
            raise InputError(None, "traits: centre_xy must be [x, y] (two finite numbers)")
    origin = np.r_[xyz[:, :2].min(axis=0), 0.0]  # local coordinates: UTM-sized numbers stay out of the fits
    xyz = xyz - origin
    lo, hi = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
    near = read_map_near(map_path, lo, hi, origin)
    centre = 0.5 * (lo + hi) if centre_xy is None else centre_xy - origin[:2]
    lg, at_stem = ground_at_stem(xyz, near, centre)
    base = float(xyz[:, 2].min())
    if not base - 1.0 <= lg.z <= base + 1.0:  # a map in another frame can still hold points under the cloud
        raise InputError(map_path, f"its ground under the cloud lies {lg.z - base:+.2f} m from the cloud's lowest "
                                   f"point ({cloud_path.name}): is the map in the cloud's frame?")
    return {"ground_z": lg.z, "ground_method": lg.method, "ground_at": "stem base" if at_stem else "box centre",
            "ground_xy": (np.asarray(lg.xy) + origin[:2]).tolist(), "ground": str(map_path)}


@stage_app("traits")
def main(cfg: DictConfig, out: Path) -> dict:
    path = Path(cfg.cloud)
    name = cfg.name or path.stem
    tcfg, extra = to_container(cfg.traits), {"cloud": str(path)}
    if cfg.get("ground") is not None and tcfg.get("ground_z") is None:
        extra.update(map_ground(path, Path(cfg.ground), cfg.get("centre_xy")))
        tcfg["ground_z"] = extra["ground_z"]
    cloud, traits = measure_file(path, tcfg, name, bool(cfg.progress))
    summary = write_traits(out, cloud, traits, {**extra, "config": tcfg})
    log.info("%s: height %.3f m, bifurcations %d, LWR %.2f", name, traits.height.height_m,
             traits.accurate.bifurcations.deg3, traits.leaf_wood.lwr)
    return summary


if __name__ == "__main__":
    main()
