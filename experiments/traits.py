"""``sapling-jax traits cloud=PATH out=DIR``: height, skeleton, bifurcations, leaf/wood, LWR, leaf profile.

Writes into ``out=``: ``traits.json`` and, with ``<name>`` the cloud's stem, the files of the paper's own
pipeline: ``skeleton-<name>.pcd`` (accurate skeleton nodes), ``topology-<name>.ply`` (vertex + edge
``vertex1/vertex2``), ``leaf-nodes-<name>.pcd`` (tips of the over-skeleton), ``leaf-region-<name>.pcd``,
``rest-region-<name>.pcd``, ``leaf-density-kde-<name>.png`` and ``traits-<name>.png`` (skeleton, leaf, wood).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import open3d as o3d
from omegaconf import DictConfig

from sapling_jax.io import Cloud, InputError, atomic_path, read_cloud, write_cloud, write_figure, write_json
from sapling_jax.pipeline.app import stage_app, to_container
from sapling_jax.traits.measure import Traits, measure_traits
from sapling_jax.traits.plots import kde_figure, three_panel_figure

log = logging.getLogger("sapling_jax.traits")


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
    write_cloud(out / f"skeleton-{name}.pcd", Cloud(acc.tree.nodes + off))
    lines = o3d.geometry.LineSet(o3d.utility.Vector3dVector(acc.topology.nodes + off),
                                 o3d.utility.Vector2iVector(acc.topology.edges.astype(np.int32)))
    with atomic_path(out / f"topology-{name}.ply") as tmp:
        if not o3d.io.write_line_set(str(tmp), lines, write_ascii=False):
            raise OSError(f"open3d could not write {tmp}")
    write_cloud(out / f"leaf-nodes-{name}.pcd", Cloud(lw.tips + off))
    write_cloud(out / f"leaf-region-{name}.pcd", cloud.select(lw.leaf))
    write_cloud(out / f"rest-region-{name}.pcd", cloud.select(~lw.leaf))
    xyz = cloud.xyz
    for fname, fig in ((f"leaf-density-kde-{name}.png", kde_figure(traits.profile, name)),
                       (f"traits-{name}.png", three_panel_figure(xyz, acc.topology.nodes + off,
                                                                 acc.topology.edges, lw.leaf, name))):
        write_figure(out / fname, fig)
    summary = {**traits.summary(), **(extra or {})}
    write_json(out / "traits.json", summary)
    return summary


@stage_app("traits")
def main(cfg: DictConfig, out: Path) -> dict:
    path = Path(cfg.cloud)
    name = cfg.name or path.stem
    cloud, traits = measure_file(path, to_container(cfg.traits), name, bool(cfg.progress))
    summary = write_traits(out, cloud, traits, {"cloud": str(path), "config": to_container(cfg.traits)})
    log.info("%s: height %.3f m, bifurcations %d, LWR %.2f", name, traits.height.height_m,
             traits.accurate.bifurcations.deg3, traits.leaf_wood.lwr)
    return summary


if __name__ == "__main__":
    main()
