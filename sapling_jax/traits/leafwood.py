"""Leaf/wood split that does not depend on the cloud's source: features on a common voxel density.

Truth mesh samples lie ~3 mm apart, a TLS scan of a sapling ~9 mm, a NeRF export 6–11 mm; a ``k``-neighbour
feature spans a different metric radius on each, so a model fitted on one source misreads the others. Every
cloud is therefore reduced first to the centroids ``c_v`` of its occupied voxels of edge ``v`` (one point per
``v × v`` of surface whatever the source, as long as the source is at least that dense); the features
(``features.point_features``), the two-stage ``P(wood)`` (``classifier.cascade_probability``) and its kNN
smoothing are computed on the ``c_v``, and every point takes the ``P(wood)`` of its voxel. With ``flow`` the
features include the connectivity of the ``c_v`` graph (``features.flow_features``: how many voxels' shortest
paths to the stem base run next to ``c_v``), which tells a twig inside the crown from the leaves around it.
With ``gap_closing`` the wood is then closed along that path forest (``features.close_wood_gaps``): a voxel on
the path between two voxels of ``P̄ ≥ p_wood`` at most ``length_m`` apart is given ``P̄ ≥ p_wood`` (the thin
twig between the stem and a wood voxel further out reads as leaf on its own). A model whose later stages were
fitted with the path context (``classifier.path_context_names``) reads the previous stage's P along that forest.
The ground of a TLS column or a NeRF export (a plane under the sapling) is neither leaf nor wood:
``ground_mask`` sets it aside before the voxels are built. The leaf threshold is either the model's fixed
``threshold`` or (``threshold_rule: expected``) set per cloud from the expected leaf count: with ``P_n`` the
last stage's P(wood) of point ``n``'s voxel, a calibrated ``P`` expects ``Σ_n (1 − P_n)`` leaf points, and
``t`` is the quantile of the smoothed ``P̄`` at that share (a needle-leaved conifer, whose needles score
0.4–0.6, and a leafy broadleaf need thresholds ~0.2 apart; the expected count sees both). The model
(``configs/traits/wood/*.yaml`` with a ``voxel_m`` key) is fitted by ``python benchmarks/traits.py fit`` on a mix
of sources.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from sapling_jax.traits.classifier import (
    CONTEXT_K,
    MlpWoodModel,
    WoodModel,
    cascade_probability,
    smooth,
    stage_from_config,
    uses_path_context,
)
from sapling_jax.traits.features import (
    axis_consistency,
    ball_feature_names,
    ball_features,
    ball_moments,
    close_wood_gaps,
    extent_feature_names,
    extent_features,
    flow_feature_names,
    flow_features,
    line_support,
    neighbours,
    path_forest,
)
from sapling_jax.traits.segmentation import LeafWood, segment_features
from sapling_jax.traits.topology import TreeGraph


@dataclass
class VoxelWoodModel:
    voxel_m: float  # v: edge of the common voxel
    stages: list[WoodModel | MlpWoodModel]
    threshold: float  # leaf = smoothed P(wood) <= threshold
    smooth_k: int = 8
    smooth_rounds: int = 2
    ground: dict = field(default_factory=dict)  # ground_mask options; {"enabled": False} keeps every point
    fitted_on: str = ""
    levels_m: tuple[float, ...] = (0.005, 0.01, 0.02)  # voxel edge of each feature level (the first is v)
    radius_factor: float = 4.0  # ball radius of a level = factor x its voxel edge
    extent: bool = False  # features.extent_features and axis_consistency after the base features
    flow: bool = False  # features.flow_features (path frequency, geodesic ratio) last
    threshold_rule: str = "fixed"  # "fixed": ``threshold``; "expected": expected_leaf_threshold per cloud
    gap_p_wood: float = 1.0  # gap closing: P̄ of the wood voxels it joins (and gives the gap)
    gap_m: float = 0.0  # gap closing: longest gap closed along the path forest (0: none)


def voxel_model_from_config(cfg: Mapping) -> VoxelWoodModel:
    """:class:`VoxelWoodModel` from a ``configs/traits/wood`` mapping; ValueError when it has no ``voxel_m``."""
    if cfg.get("voxel_m") is None:
        raise ValueError("the wood model has no voxel_m: it was fitted on raw points (not a voxel model)")
    return VoxelWoodModel(float(cfg["voxel_m"]), [stage_from_config(m) for m in cfg["stages"]],
                          float(cfg["threshold"]), int(cfg.get("smooth_k", 8)), int(cfg.get("smooth_rounds", 2)),
                          dict(cfg.get("ground") or {}), str(cfg.get("fitted_on", "")),
                          tuple(float(v) for v in cfg.get("levels_m", (cfg["voxel_m"],))),
                          float(cfg.get("radius_factor", 4.0)), bool(cfg.get("extent_features", False)),
                          bool(cfg.get("flow_features", False)), threshold_rule(cfg.get("threshold_rule", "fixed")),
                          *gap_closing(cfg.get("gap_closing")))


def gap_closing(cfg: Mapping | None) -> tuple[float, float]:
    """(p_wood, length_m) of a model's ``gap_closing`` mapping ((1, 0): none)."""
    if not cfg:
        return 1.0, 0.0
    p, gap = float(cfg["p_wood"]), float(cfg["length_m"])
    if not 0.0 < p <= 1.0 or gap < 0.0:
        raise ValueError(f"gap_closing needs 0 < p_wood <= 1 and length_m >= 0, got {p}, {gap}")
    return p, gap


def threshold_rule(rule: str) -> str:
    if rule not in ("fixed", "expected"):
        raise ValueError(f"unknown wood model threshold_rule {rule!r} (fixed or expected)")
    return rule


def voxel_centroids(xyz: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) centroids of the occupied voxels of edge ``voxel_m`` and (N,) each point's voxel index."""
    _, inverse, count = np.unique(cell_keys(xyz, voxel_m), return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.column_stack([np.bincount(inverse, weights=xyz[:, i], minlength=len(count)) for i in range(3)])
    return sums / count[:, None], inverse


def cell_keys(xyz: np.ndarray, cell_m: float) -> np.ndarray:
    """(N,) one int64 per grid cell of edge ``cell_m`` over the columns of ``xyz`` (N, D)."""
    ijk = np.floor((xyz - xyz.min(axis=0)) / cell_m).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    key = np.zeros(len(xyz), dtype=np.int64)
    for i in range(xyz.shape[1]):
        key = key * dims[i] + ijk[:, i]
    return key


def ground_mask(xyz: np.ndarray, cell_m: float = 0.1, band_m: float = 0.02, min_cover: float = 0.7,
                iterations: int = 5) -> np.ndarray:
    """(N,) points within ``band_m`` of the ground plane ``z = a x + b y + c`` (or below it).

    The plane is fitted to the lowest point of every ``cell_m`` grid cell, keeping the cells whose lowest point
    lies within ``2 band_m`` of the current plane (started level at the 20th percentile of those lowest points).
    A cloud of the sapling alone has no such plane: when under ``min_cover`` of the cells' lowest points lie on
    it, no point is ground.
    """
    _, inverse = np.unique(cell_keys(xyz[:, :2], cell_m), return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.lexsort((xyz[:, 2], inverse))
    first = order[np.r_[0, np.flatnonzero(np.diff(inverse[order])) + 1]]
    low = xyz[first]
    if len(low) < 10:
        return np.zeros(len(xyz), dtype=bool)
    A = np.column_stack([low[:, :2], np.ones(len(low))])
    w = np.array([0.0, 0.0, np.percentile(low[:, 2], 20)])
    for _ in range(iterations):
        on = np.abs(low[:, 2] - A @ w) <= 2 * band_m
        if on.sum() < 3:
            return np.zeros(len(xyz), dtype=bool)
        w = np.linalg.lstsq(A[on], low[on, 2], rcond=None)[0]
    if np.mean(np.abs(low[:, 2] - A @ w) <= band_m) < min_cover:
        return np.zeros(len(xyz), dtype=bool)
    return xyz[:, 2] - (xyz[:, :2] @ w[:2] + w[2]) <= band_m


def feature_names(levels_m, radius_factor: float = 4.0, extent: bool = False, flow: bool = False) -> list[str]:
    radii = [radius_factor * v for v in levels_m]
    return (ball_feature_names(radii) + ["line_support", "height"] + (extent_feature_names(radii) if extent else [])
            + (flow_feature_names() if flow else []))


def voxel_features(centroids: np.ndarray, knn: tuple[np.ndarray, np.ndarray], base_z: float, top_z: float,
                   levels_m=(0.005, 0.01, 0.02), radius_factor: float = 4.0, extent: bool = False,
                   flow: bool = False, forest: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(V, F) features (:func:`feature_names`) of the finest voxel centroids ``c_v`` (``knn`` their
    neighbours): :func:`features.ball_features` in a ball of ``radius_factor × v_l`` on the centroids of
    each coarser level ``v_l`` (taken by the fine centroid's coarse voxel), the line support of ``c_v`` within
    ``v/2`` and the relative height ``(z − base_z) / (top_z − base_z)``; with ``extent`` then
    :func:`features.extent_features` of every level and the :func:`features.axis_consistency` of each
    level with the next; with ``flow`` last :func:`features.flow_features` on the ``c_v`` graph of edges up to
    ``radius_factor × v`` (``forest``: its :func:`features.path_forest`, computed when None)."""
    d, j = knn
    cols, extra, axes = [], [], []
    for level, v in enumerate(levels_m):
        if level == 0:
            pts, dj, inverse = centroids, knn, np.arange(len(centroids))
        else:
            pts, inverse = voxel_centroids(centroids, v)
            dj = neighbours(pts, j.shape[1])
        m = ball_moments(pts, *dj, radius_factor * v)
        cols.append(ball_features(pts, *dj, radius_factor * v, moments=m)[inverse])
        if extent:
            extra.append(extent_features(m[0], m[1], radius_factor * v, v)[inverse])
            axes.append(m[2][inverse, :, 2])
    cols.append(line_support(centroids, j[:, :16], levels_m[0] / 2)[:, None])
    cols.append(((centroids[:, 2] - base_z) / max(top_z - base_z, 1e-9))[:, None])
    if extent:
        cols += extra + [axis_consistency(a, b)[:, None] for a, b in zip(axes[:-1], axes[1:])]
    if flow:
        cols.append(flow_features(centroids, d, j, radius_factor * levels_m[0], forest))
    return np.concatenate(cols, axis=1)


def voxel_wood_probabilities(xyz: np.ndarray, model: VoxelWoodModel, base_z: float,
                             top_z: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N,) smoothed ``P̄(wood)`` (after the model's gap closing) and (N,) unsmoothed last-stage ``P(wood)`` of
    each point's voxel (both NaN on the ground) and (N,) the ground mask."""
    options = {k: v for k, v in model.ground.items() if k != "enabled"}
    ground = ground_mask(xyz, **options) if model.ground.get("enabled", True) else np.zeros(len(xyz), dtype=bool)
    p, raw = np.full(len(xyz), np.nan), np.full(len(xyz), np.nan)
    keep = np.flatnonzero(~ground)
    if len(keep) == 0:
        return p, raw, ground
    c, inverse = voxel_centroids(xyz[keep], model.voxel_m)
    knn = neighbours(c, max(CONTEXT_K))
    needs_forest = model.flow or model.gap_m > 0 or any(uses_path_context(m) for m in model.stages[1:])
    forest = path_forest(c, *knn, model.radius_factor * model.levels_m[0]) if needs_forest else None
    f = voxel_features(c, knn, base_z, top_z, model.levels_m, model.radius_factor, model.extent, model.flow, forest)
    pv = cascade_probability(model.stages, f, c, knn[1], forest)
    ps = smooth(pv, c, model.smooth_k, model.smooth_rounds, knn[1])
    if model.gap_m > 0:
        ps = np.where(close_wood_gaps(ps >= model.gap_p_wood, forest[0], c, model.gap_m),
                      np.maximum(ps, model.gap_p_wood), ps)
    p[keep] = ps[inverse]
    raw[keep] = pv[inverse]
    return p, raw, ground


def voxel_wood_probability(xyz: np.ndarray, model: VoxelWoodModel, base_z: float,
                           top_z: float) -> tuple[np.ndarray, np.ndarray]:
    """(N,) smoothed ``P(wood)`` of each point's voxel (NaN on the ground) and (N,) the ground mask."""
    p, _, ground = voxel_wood_probabilities(xyz, model, base_z, top_z)
    return p, ground


def expected_leaf_threshold(p_smoothed: np.ndarray, p_raw: np.ndarray) -> float:
    """``t`` with ``|{n : P̄_n ≤ t}| ≈ Σ_n (1 − P_n)`` over the finite entries: the quantile of the smoothed
    ``P̄`` at the expected leaf share ``mean(1 − P)`` of the unsmoothed ``P`` (−inf: no point is leaf, on a
    cloud without finite entries or expecting none)."""
    ok = np.isfinite(p_smoothed) & np.isfinite(p_raw)
    share = float(np.mean(1.0 - p_raw[ok])) if ok.any() else 0.0
    if share <= 0.0:
        return -np.inf
    return float(np.quantile(p_smoothed[ok], min(share, 1.0)))


def leaf_threshold(model: VoxelWoodModel, p_smoothed: np.ndarray, p_raw: np.ndarray) -> float:
    """The model's leaf threshold on ``P̄`` for this cloud: fixed, or :func:`expected_leaf_threshold`."""
    return expected_leaf_threshold(p_smoothed, p_raw) if model.threshold_rule == "expected" else model.threshold


def segment_voxel_features(xyz: np.ndarray, model: VoxelWoodModel, base_z: float, top_z: float, tree: TreeGraph,
                           contraction: tuple[np.ndarray, np.ndarray], leaf_off_length_m: float = 0.2,
                           min_bushiness: float = 1.4, threshold: float | None = None,
                           probabilities: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> LeafWood:
    """Leaf = non-ground points whose voxel's smoothed ``P(wood)`` is at most the model's threshold
    (:func:`leaf_threshold`, or ``threshold``), with :func:`segmentation.segment_features`' leaf-off check on
    ``tree``; ground points are ``other`` (neither leaf nor wood). ``probabilities``: this cloud's
    :func:`voxel_wood_probabilities` under ``model`` where they were already computed."""
    p, raw, ground = probabilities or voxel_wood_probabilities(xyz, model, base_z, top_z)
    t = leaf_threshold(model, p, raw) if threshold is None else float(threshold)
    how = "expected leaf count" if threshold is None and model.threshold_rule == "expected" else "fixed"
    return segment_features(xyz, np.where(ground, np.inf, p), t, tree, contraction, leaf_off_length_m,
                            min_bushiness, f"features: P(wood) <= {t:.3f} ({how}) on {model.voxel_m * 100:g} cm "
                            f"voxels, model {model.fitted_on}; {int(ground.sum())} ground points", other=ground)


def segment_from_config(xyz: np.ndarray, leaf_cfg: Mapping, base_z: float, top_z: float, tree: TreeGraph,
                        contraction: tuple[np.ndarray, np.ndarray],
                        probabilities: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> LeafWood:
    """:func:`segment_voxel_features` with a traits config's ``leaf`` mapping (``rule: features``, ``model`` a
    voxel model from ``configs/traits/wood``, ``threshold``: ``model`` or a number, the leaf-off check's
    ``leaf_off_length_m`` and ``min_bushiness``)."""
    threshold = leaf_cfg.get("threshold", "model")
    return segment_voxel_features(xyz, voxel_model_from_config(leaf_cfg["model"]), base_z, top_z, tree, contraction,
                                  float(leaf_cfg.get("leaf_off_length_m", 0.2)),
                                  float(leaf_cfg.get("min_bushiness", 1.4)),
                                  None if threshold == "model" else float(threshold), probabilities)
