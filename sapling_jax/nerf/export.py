"""A trained field as a metric point cloud ``S_ij`` (in the map frame, offset added back).

- Density sampling: a voxel grid of ``voxel`` size inside the sapling box (optionally jittered),
  restricted to occupied cells, keeping points with opacity ``1 − exp(−σ·voxel) > opacity_threshold``;
  normals ``n = −∇σ / ‖∇σ‖``; colour ``c(x, −n)`` (the surface seen head-on, mean appearance).
- Depth back-projection: each pixel of the given views gives ``o + D·d`` where the accumulation
  ``A > acc_threshold`` (ns-export uses 0.5, SiLVR 0.98), coloured by the rendered colour; ``D`` is
  the median depth by default (the first surface, not a blend of a twig and the ground behind it), or the
  normalised median (where the accumulation reaches ``A/2``: a twig thinner than a pixel never makes its ray
  half opaque, so it has no median depth; with ``acc_threshold < ½`` it is kept).
- Background and fog (:mod:`.visibility`): pixels whose depth lies within ``min_exit_gap`` of where their ray
  leaves the marching box (the background painted on the box's far faces) are dropped, and optionally points
  that more than ``max_see_through`` of the views observing them look past (space carving).
- Floaters above the crown (:func:`drop_floaters_above`) and blobs beside the sapling (:func:`keep_sapling`):
  above the ground band only the pieces joined to the stem at the box centre (:func:`stem_base`) are kept.
- Statistical outlier removal (open3d): drop points whose mean distance to ``k`` neighbours exceeds
  the global mean by ``std_ratio`` standard deviations.
Coordinates are local (re-centred) until :func:`to_frame` adds ``offset`` (and optionally maps by
``T_E_frame`` into Earth coordinates).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from sapling_jax.geometry.ground import GroundGrid, ground_grid, stem_base
from sapling_jax.io.cloud import Cloud
from sapling_jax.io.frames import Frames

from .consistency import DepthMap, support
from .field import RadianceField, shared_field
from .occupancy import OccupancyGrid, lookup
from .rays import pixel_directions
from .renderer import render_camera_rays
from .scene import SceneSetup
from .visibility import box_exit_gap, see_through_fraction


@partial(jax.jit, static_argnames=("model",))
def _density_normal_color(model: RadianceField, params, x01: jax.Array, side: float):
    # model: a shared_field model (params carry the "scene" variables), so one program serves every sapling
    def sigma_sum(x):
        return jnp.sum(model.apply(params, x, method=RadianceField.density))

    sigma = model.apply(params, x01, method=RadianceField.density)
    grad = jax.grad(sigma_sum)(x01) / side  # ∂σ/∂x in world units
    n = -grad / jnp.maximum(jnp.linalg.norm(grad, axis=-1, keepdims=True), 1e-12)
    _, rgb = model.apply(params, x01, -n, jnp.full(x01.shape[0], -1, jnp.int32))
    return sigma, n, rgb


_lookup = jax.jit(lookup)


def density_cloud(model: RadianceField, params, grid: OccupancyGrid, scene: SceneSetup, voxel: float,
                  opacity_threshold: float = 0.5, jitter: bool = False, seed: int = 0, chunk: int = 65536
                  ) -> Cloud:
    """Points of the voxel grid in ``scene.aabb`` whose cell opacity exceeds the threshold (local coordinates).

    The field (as :func:`~.field.shared_field`: its scene constants as variables) and the occupancy look-up run
    on chunks of ``chunk`` points: their programs compile once for every sapling of a preset."""
    lo, hi = scene.aabb
    glo, ghi = scene.grid_box
    side = float(ghi[0] - glo[0])
    shared, own = shared_field(model)
    params = {**params, **own}
    axes = [np.arange(lo[a] + voxel / 2, hi[a], voxel) for a in range(3)]
    rng = np.random.default_rng(seed)
    xs, ns, cs = [], [], []
    ny, nz = len(axes[1]), len(axes[2])
    yz = np.stack(np.meshgrid(axes[1], axes[2], indexing="ij"), -1).reshape(-1, 2)
    plane = np.full((-(-ny * nz // chunk) * chunk, 3), -1.0)  # a plane's x01, padded to whole chunks
    pending: list[np.ndarray] = []
    n_pending = 0

    def flush(pts: np.ndarray) -> None:
        for s in range(0, len(pts), chunk):
            p = pts[s:s + chunk]
            pad = np.zeros((chunk, 3), np.float32)
            pad[:len(p)] = (p - glo) / side
            sigma, n, rgb = jax.device_get(_density_normal_color(shared, params, jnp.asarray(pad), side))
            keep = (1.0 - np.exp(-sigma[:len(p)] * voxel)) > opacity_threshold
            xs.append(p[keep])
            ns.append(n[:len(p)][keep])
            cs.append(rgb[:len(p)][keep])

    for x in axes[0]:
        pts = np.column_stack([np.full(ny * nz, x), yz])
        if jitter:
            pts = pts + rng.uniform(-voxel / 2, voxel / 2, pts.shape)
        plane[:len(pts)] = (pts - glo) / side
        occ = np.concatenate([np.asarray(_lookup(grid, jnp.asarray(plane[s:s + chunk], jnp.float32)))
                              for s in range(0, len(plane), chunk)])[:len(pts)]
        pending.append(pts[occ])
        n_pending += int(occ.sum())
        if n_pending >= chunk:
            flush(np.concatenate(pending))
            pending, n_pending = [], 0
    if pending:
        flush(np.concatenate(pending))
    xyz = np.concatenate(xs) if xs else np.zeros((0, 3))
    return Cloud(xyz, np.clip(np.concatenate(cs), 0, 1) if cs else None,
                 normals=np.concatenate(ns).astype(np.float64) if ns else None)


def depth_maps(model: RadianceField, params, grid: OccupancyGrid, scene: SceneSetup, frames: Frames,
               stride: int = 1, chunk: int = 4096, median: bool = True, spread: bool = False,
               normalised: bool = False) -> tuple[list[DepthMap], list[np.ndarray]]:
    """Every view's rendered median depth (``inf`` where ``A < ½``; the expected depth ``D`` with
    ``median=False``; the normalised median, reached at ``A/2``, with ``normalised``) and accumulation (and with
    ``spread`` the depth spread) at every ``stride``-th pixel, and its colours ``(h·w, 3)``; depths are ray
    distances (unit directions)."""
    maps, colours = [], []
    spec = scene.eval_render()
    for cam, T in zip(frames.cameras, frames.T_frame_cam, strict=True):
        d_cam = pixel_directions(cam).reshape(cam.height, cam.width, 3)[::stride, ::stride]
        h, w = d_cam.shape[:2]
        out = render_camera_rays(model, params, T[:3, :3], T[:3, 3], d_cam.reshape(-1, 3), grid, spec, chunk,
                                 spread=spread, normalised=normalised)
        key = "depth_median_normalised" if normalised else "depth_median" if median else "depth"
        depth = out[key].reshape(h, w).astype(np.float64)
        maps.append(DepthMap(cam, np.asarray(T, np.float64), stride, depth, out["acc"].reshape(h, w),
                             out["depth_spread"].reshape(h, w) if spread else None))
        colours.append(out["rgb"])
    return maps, colours


def back_project(view: DepthMap, acc_threshold: float, max_spread: float | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Points ``o + D·d`` (local) of the pixels with ``A > acc_threshold``, a finite depth and, with
    ``max_spread``, a depth spread ``t_¾ − t_¼ ≤ max_spread`` (a surface, not fog), and their flat pixel indices."""
    cam, T, s = view.camera, view.T_local_cam, view.stride
    d = pixel_directions(cam).reshape(cam.height, cam.width, 3)[::s, ::s].reshape(-1, 3) @ T[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    depth = view.depth.reshape(-1)
    ok = (view.acc.reshape(-1) > acc_threshold) & np.isfinite(depth)
    if max_spread is not None:
        if view.spread is None:
            raise ValueError("max_spread needs depth maps rendered with their spread")
        ok &= view.spread.reshape(-1) <= max_spread
    idx = np.flatnonzero(ok)
    return T[:3, 3] + depth[idx, None] * d[idx], idx


def depth_cloud(model: RadianceField, params, grid: OccupancyGrid, scene: SceneSetup, frames: Frames,
                acc_threshold: float = 0.98, stride: int = 1, chunk: int = 4096, median: bool = True,
                min_views: int = 0, tol: float = 0.01, window: int = 1, max_spread: float | None = None,
                normalised: bool = False, min_exit_gap: float = 0.0, max_see_through: float = 1.0) -> Cloud:
    """Back-projected depths of the views of ``frames`` (every ``stride``-th pixel), local coordinates:
    the median depth (first surface; needs ``A ≥ ½``), with ``normalised`` the depth where the accumulation
    reaches ``A/2`` (any ``acc_threshold``), or, with ``median=False``, the expected depth.

    ``min_views > 0`` keeps only points that at least that many other views confirm
    (:func:`~.consistency.support` with tolerance ``tol`` and neighbourhood ``window``; median depth only);
    ``max_spread`` keeps only pixels whose opacity rises from ¼ to ¾ within that depth (no fog);
    ``min_exit_gap`` / ``max_see_through``: :func:`fuse_depth_maps`."""
    if not median and min_views > 0:
        raise ValueError("the multi-view check needs the median depth (median=True)")
    maps, colours = depth_maps(model, params, grid, scene, frames, stride, chunk, median, max_spread is not None,
                               normalised)
    return fuse_depth_maps(maps, colours, scene.aabb, acc_threshold, min_views, tol, window, max_spread,
                           march_box=np.asarray(scene.render.aabb), min_exit_gap=min_exit_gap,
                           max_see_through=max_see_through)


def fuse_depth_maps(maps: list[DepthMap], colours: list[np.ndarray], aabb, acc_threshold: float,
                    min_views: int = 0, tol: float = 0.01, window: int = 1, max_spread: float | None = None,
                    march_box=None, min_exit_gap: float = 0.0, max_see_through: float = 1.0) -> Cloud:
    """The back-projected points (:func:`back_project`) of ``maps`` inside ``aabb`` with support
    ``n(p) ≥ min_views``, coloured. With ``min_exit_gap > 0`` a point must lie more than that ray length before
    its ray leaves ``march_box`` (default ``aabb``; :func:`~.visibility.box_exit_gap`: not the background), and
    with ``max_see_through < 1`` at most that fraction of the views observing it may look past it
    (:func:`~.visibility.see_through_fraction`, tolerance ``tol``, neighbourhood ``window``)."""
    lo, hi = np.asarray(aabb)
    box = np.asarray(aabb if march_box is None else march_box, np.float64)
    xs, cs, src = [], [], []
    for j, (view, rgb) in enumerate(zip(maps, colours, strict=True)):
        p, idx = back_project(view, acc_threshold, max_spread)
        keep = np.all((p >= lo) & (p <= hi), axis=1)
        if min_exit_gap > 0:
            keep &= box_exit_gap(p, np.broadcast_to(view.T_local_cam[:3, 3], p.shape), box) > min_exit_gap
        xs.append(p[keep])
        cs.append(rgb[idx[keep]])
        src.append(np.full(int(keep.sum()), j))
    xyz, rgb, source = np.concatenate(xs), np.concatenate(cs), np.concatenate(src)
    if min_views > 0:
        keep = support(xyz, source, maps, tol, window) >= min_views
        xyz, rgb = xyz[keep], rgb[keep]
    if max_see_through < 1.0:
        keep = see_through_fraction(xyz, maps, tol, window)[0] <= max_see_through
        xyz, rgb = xyz[keep], rgb[keep]
    return Cloud(xyz, np.clip(rgb, 0, 1))


def remove_outliers(cloud: Cloud, k: int = 20, std_ratio: float = 2.0) -> Cloud:
    """open3d statistical outlier removal (keeps every attribute of the surviving points)."""
    if len(cloud) <= k:
        return cloud
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.xyz))
    _, idx = pcd.remove_statistical_outlier(nb_neighbors=k, std_ratio=std_ratio)
    return cloud.select(np.sort(np.asarray(idx, dtype=np.int64)))


def eps_components(xyz: np.ndarray, eps: float) -> np.ndarray:
    """(N,) component label of each point in the graph joining points closer than ``eps``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(xyz)
    pairs = cKDTree(xyz).query_pairs(eps, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def keep_sapling(cloud: Cloud, centre_xy: np.ndarray, eps: float = 0.05, axis_radius: float = 0.1,
                 ground: GroundGrid | None = None, band: float = 0.08, cell_m: float = 0.25) -> Cloud:
    """The sapling and its ground, without the blobs beside it: of the points more than ``band`` above the
    ground ``z_g(x, y)`` (``ground``, else the cloud's own lower envelope, :func:`ground_grid`), only the
    ``eps``-graph components that come within ``axis_radius`` of the vertical axis through ``centre_xy`` are
    kept (the dome is walked around the sapling, so its box is centred on the stem; where no component comes
    that close, the nearest one), and every point of the ground band.

    The blobs are the background and the unseen space between the views that the field fills with density
    (demo, COLMAP poses: 30–55 % of the above-ground points, 0.3–0.6 m from the true surface); a crown
    reconstructed in pieces ``eps`` apart stays one component. ``eps <= 0``: unchanged."""
    if len(cloud) < 2 or eps <= 0:
        return cloud
    xyz = cloud.xyz
    z_g = (ground if ground is not None else ground_grid(xyz, cell_m)).height_at(xyz)
    above = np.flatnonzero(xyz[:, 2] > z_g + band)
    if len(above) == 0:
        return cloud
    label = eps_components(xyz[above], eps)
    r = np.linalg.norm(xyz[above, :2] - np.asarray(centre_xy, np.float64)[:2], axis=1)
    nearest = np.full(label.max() + 1, np.inf)
    np.minimum.at(nearest, label, r)
    seeds = nearest <= max(axis_radius, nearest.min())
    keep = np.ones(len(cloud), dtype=bool)
    keep[above] = seeds[label]
    return cloud.select(np.flatnonzero(keep))


def drop_floaters_above(cloud: Cloud, eps: float = 0.03, gap: float = 0.0, box_top: float | None = None,
                        stem: int | None = None) -> Cloud:
    """Without the pieces floating above the crown: of the connected components of the ``eps``-radius graph,
    those starting more than ``gap`` above the top ``z_top`` of the sapling are dropped, and with ``box_top``
    also every other component reaching within ``eps`` of the box's top face. The sapling is the largest
    component (the sapling with its ground) and, where ``stem`` (a point index, :func:`stem_base`) is given, the
    component of that point too: a stem the field left a few cm short of the ground is not joined to it, and
    the ground alone is then the largest piece (demo s02-08 at 541 CPU steps: the whole sapling was dropped).

    Height is measured from the cloud (``traits``), so one sheet of density at the top of the box sets it;
    a piece beside or below the crown, such as a twig the export found unconnected, is kept. The leader's last
    centimetres are often such a piece, a few cm above ``z_top`` (hence ``gap``); the fog the background paints
    above the crown reaches up to the box top, which the sapling, boxed with a margin, does not."""
    if len(cloud) < 2 or eps <= 0:
        return cloud
    label = eps_components(cloud.xyz, eps)
    z = cloud.xyz[:, 2]
    main = np.zeros(label.max() + 1, dtype=bool)
    main[np.argmax(np.bincount(label))] = True
    if stem is not None:
        main[label[stem]] = True
    top = z[main[label]].max()
    lowest = np.full(label.max() + 1, np.inf)
    highest = np.full(label.max() + 1, -np.inf)
    np.minimum.at(lowest, label, z)
    np.maximum.at(highest, label, z)
    keep = lowest <= top + gap
    if box_top is not None:
        keep &= (highest < box_top - eps) | main
    return cloud.select(np.flatnonzero(keep[label]))


def isolate_sapling(cloud: Cloud, aabb: np.ndarray, ground: GroundGrid | None = None, floaters_eps: float = 0.05,
                    floaters_gap: float = 0.0, box_top: bool = False, component_eps: float = 0.0,
                    axis_radius: float = 0.1, band: float = 0.08, cell_m: float = 0.25) -> Cloud:
    """The sapling of the box ``aabb`` (2, 3): the pieces floating above its crown dropped
    (:func:`drop_floaters_above`, the sapling found from its stem at the box centre, :func:`stem_base`), then the
    blobs beside it (:func:`keep_sapling`, ``component_eps`` 0: off). The export stage's filters after the
    outliers, shared with the coupling ablation. Without a LiDAR ``ground`` both use the cloud's lower envelope,
    built once here."""
    if len(cloud) < 2:
        return cloud
    aabb = np.asarray(aabb, np.float64)
    centre_xy = 0.5 * (aabb[0, :2] + aabb[1, :2])
    ground = ground if ground is not None else ground_grid(cloud.xyz, cell_m)
    stem = stem_base(cloud.xyz, centre_xy, axis_radius, ground, band, cell_m)
    cloud = drop_floaters_above(cloud, floaters_eps, floaters_gap, float(aabb[1, 2]) if box_top else None, stem)
    return keep_sapling(cloud, centre_xy, component_eps, axis_radius, ground, band, cell_m)


def drop_below_ground(cloud: Cloud, ground: GroundGrid, tol: float = 0.05) -> Cloud:
    """Without the points under the ground ``z < z_g(x, y) − tol`` (``ground`` from the LiDAR map, in the
    cloud's coordinates): nothing is seen through the ground, so density there is a floater — and the
    height trait is measured from the cloud's base."""
    if len(cloud) == 0:
        return cloud
    return cloud.select(np.flatnonzero(cloud.xyz[:, 2] >= ground.height_at(cloud.xyz) - tol))


def to_frame(cloud: Cloud, offset: np.ndarray, T_E_frame: np.ndarray | None = None) -> Cloud:
    """Local → frame coordinates (``x + offset``), then optionally → Earth by ``T_E_frame``."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(offset, np.float64)
    if T_E_frame is not None:
        T = np.asarray(T_E_frame, np.float64) @ T
    return cloud.transformed(T)
