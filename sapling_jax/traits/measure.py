"""``measure_traits(cloud, cfg) -> Traits``: every trait of one sapling cloud.

Height from the full cloud; bifurcations from the accurate skeleton (``down_sample`` 0.008 m, then
twigs shorter than ``prune_length_m`` pruned; ``auto``: ``prune_voxels`` × the voxel the contraction
used); leaf/wood (``leaf.rule``) by wood probability from local geometric features (``features``, the
project's default), the paper's tip-radius rule or the terminal-subtree rule on the over-skeletonised
graph; the vertical profile of the leaf points. Coordinates are re-centred on the cloud's centroid first
(float64 offset kept), so UTM-sized clouds give the same answer as local ones.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from functools import cache
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from sapling_jax.io.cloud import Cloud
from sapling_jax.io.errors import InputError
from sapling_jax.traits.bifurcations import Bifurcations, PruningCurve, count_bifurcations, pruning_curve
from sapling_jax.traits.classifier import CONTEXT_K, cascade_probability, model_from_config, smooth
from sapling_jax.traits.features import neighbours, point_features
from sapling_jax.traits.height import Height, stem_height
from sapling_jax.traits.leafwood import (
    leaf_threshold,
    segment_from_config,
    voxel_model_from_config,
    voxel_wood_probabilities,
)
from sapling_jax.traits.profile import Profile, vertical_profile
from sapling_jax.traits.segmentation import (
    LeafWood,
    radius_sweep,
    segment_features,
    segment_leaves,
    segment_subtrees,
    wood_scores,
)
from sapling_jax.traits.skeleton import Contraction, LbcParams, contract, voxel_down_sample
from sapling_jax.traits.topology import (
    Topology,
    TreeGraph,
    build_tree,
    collapse,
    farthest_point_sample,
    node_share,
    prune,
    prune_spurs,
)

MIN_POINTS = 50
# The paper's operating points (used where the config names none): accurate skeleton, over-skeleton.
ACCURATE = {"down_sample": 0.008, "prune_length_m": 0.03}
SEGMENTATION = {"down_sample": 0.001}


@dataclass
class Skeleton:
    """One operating point: contraction, rooted tree (pruned), its topology graph and bifurcations."""

    contraction: Contraction
    tree: TreeGraph
    topology: Topology
    bifurcations: Bifurcations
    pruning: PruningCurve
    prune_length_m: float
    prune_length_method: str = "given"
    join_m: float = 0.0  # junctions this close along the tree are one bifurcation


@dataclass
class Traits:
    name: str
    n_points: int
    n_dropped_nonfinite: int
    offset: np.ndarray  # (3,) re-centring offset: input coordinates = internal + offset
    height: Height
    accurate: Skeleton
    segmentation: Skeleton
    leaf_wood: LeafWood
    profile: Profile
    sweep: list[dict]
    seconds: dict[str, float] = field(default_factory=dict)
    wood_scores: dict | None = None  # when the cloud carries labels (0 wood, 1 leaf)

    def summary(self) -> dict[str, Any]:
        """The ``traits.json`` record."""
        acc = self.accurate
        out = {
            "name": self.name,
            "height_m": self.height.height_m,
            "height_method": self.height.method,
            "ground_z": self.height.ground_z + self.offset[2],
            "top_z": self.height.top_z + self.offset[2],
            "bifurcations_deg3": acc.bifurcations.deg3,
            "bifurcations_sum": acc.bifurcations.sum,
            "tips": acc.bifurcations.tips,
            "prune_length_m": acc.prune_length_m,
            "prune_length_method": acc.prune_length_method,
            "junction_join_m": acc.join_m,
            "pruning_curve": {"length_m": acc.pruning.length_m, "deg3": acc.pruning.deg3,
                              "sum": acc.pruning.sum, "tips": acc.pruning.tips},
            "n_leaf": self.leaf_wood.n_leaf,
            "n_wood": self.leaf_wood.n_wood,
            "lwr": self.leaf_wood.lwr,
            "leaf_rule": self.leaf_wood.rule,
            "leaf_radius_m": self.leaf_wood.radius_m,
            "leaf_radius_method": self.leaf_wood.radius_method,
            "leaf_radius_sweep": self.sweep,
            "n_points": self.n_points,
            "n_dropped_nonfinite": self.n_dropped_nonfinite,
            "profile": {"z_m": self.profile.z_m, "density": self.profile.density,
                        "bandwidth_m": self.profile.bandwidth_m,
                        "bandwidth_method": self.profile.bandwidth_method,
                        "layer_z_m": self.profile.layer_z_m, "occupied_m3": self.profile.occupied_m3,
                        "voxel_m": self.profile.voxel_m, "n_points": self.profile.n_points},
            "skeleton": {
                name: {"down_sample": s.contraction.voxel_m, "n_contracted": len(s.contraction.points),
                       "iterations": s.contraction.iterations, "mass_ratio": s.contraction.mass_ratio,
                       "n_frozen": s.contraction.n_frozen, "leaf_off": s.contraction.leaf_off,
                       "n_nodes": len(s.tree.nodes), "n_topology_nodes": len(s.topology.nodes)}
                for name, s in (("accurate", self.accurate), ("segmentation", self.segmentation))
            },
            "seconds": self.seconds,
        }
        if self.wood_scores is not None:
            out["wood_scores"] = self.wood_scores
        return out


def lbc_params(cfg: Mapping | None) -> LbcParams:
    """:class:`LbcParams` from a config mapping (unknown keys rejected, missing ones default)."""
    cfg = dict(cfg or {})
    names = {f.name for f in fields(LbcParams)}
    unknown = set(cfg) - names - {"fps_fraction", "fps_min", "knn", "prune_length_m", "prune_voxels",
                                    "prune_height_fraction", "node_voxels", "join_voxels", "spur_leaf_share",
                                    "spur_max_voxels", "wood_contraction", "wood_leaf_share",
                                    "wood_prune_height_fraction", "prune_max_m", "leafoff_share",
                                    "leafoff_prune_max_m"}
    if unknown:
        raise ValueError(f"unknown skeleton options: {sorted(unknown)}")
    return LbcParams(**{k: v for k, v in cfg.items() if k in names})


def skeletonize(xyz: np.ndarray, cfg: Mapping | None, pruning_lengths=(0.0,), progress: bool = False,
                height_m: float | None = None, leaf: np.ndarray | Callable[[], np.ndarray] | None = None) -> Skeleton:
    """Contraction → nodes → MST tree → pruning → topology, at one operating point (``height_m``: the
    sapling's height, for ``prune_length_m: height``; ``leaf``: (N,) leaf mask of ``xyz``, or a function giving
    it, called at most once and only where ``leafoff_share``, ``wood_contraction`` or ``spur_leaf_share`` applies).

    With ``wood_contraction`` a leafy cloud's wood points alone are contracted (:func:`contraction_points`) and
    twigs are pruned at ``wood_prune_height_fraction`` × the height instead of ``prune_height_fraction``.

    Nodes: with ``node_voxels`` the means of the contracted points on a grid of ``node_voxels`` × the
    contraction voxel (the node spacing follows the sampling, so a sparse winter cloud keeps as many nodes per
    metre of branch as a leafy one); else PC-Skeletor's ``fps_fraction`` farthest points (a share of the points:
    34 nodes for the 346 points of a 0.54 m winter sapling with 16 tips). Junctions within ``join_voxels`` ×
    the voxel along the tree count as one bifurcation. With ``spur_leaf_share`` and ``leaf``, on a cloud of curves
    (at least ``min_curves`` of the contracted points frozen: bare or needled, not broad-leaved) twigs shorter
    than ``spur_max_voxels`` × the voxel whose every node stands for more than this share of leaf points are
    removed too (:func:`prune_spurs`).

    A leaf-off cloud (:func:`leaf_off_cloud`) of thin curves is frozen by the leaf-off rule
    (:func:`~sapling_jax.traits.skeleton.leaf_off_points`: ``leafoff_neighbors``, ``leafoff_min_curves``) and pruned
    at no more than ``leafoff_prune_max_m``."""
    cfg = dict(cfg or {})
    resolved: list = []

    def leaf_mask() -> np.ndarray | None:  # the caller's mask, its function called at most once
        if not resolved:
            mask = leaf() if callable(leaf) else leaf  # a callable may return None too (no voxel model)
            resolved.append(None if mask is None else np.asarray(mask, dtype=bool))
        return resolved[0]

    points, wood_only = contraction_points(xyz, cfg, leaf_mask)
    c = contract(points, replace(lbc_params(cfg), leaf_off=leaf_off_cloud(cfg, leaf_mask)), progress=progress)
    max_m, cap = cfg.get("prune_max_m"), cfg.get("leafoff_prune_max_m")
    if c.leaf_off and cap is not None:
        max_m = float(cap) if max_m is None else min(float(cap), float(max_m))
    if cfg.get("node_voxels") is not None:
        nodes = voxel_down_sample(c.contracted, float(cfg["node_voxels"]) * c.voxel_m)
    else:
        nodes = farthest_point_sample(c.contracted, cfg.get("fps_fraction", 0.1), cfg.get("fps_min", 15))
    tree = build_tree(nodes, cfg.get("knn", 15))
    join_m = float(cfg.get("join_voxels") or 0.0) * c.voxel_m
    curve = pruning_curve(tree, pruning_lengths, join_m)
    fraction = float(cfg.get("prune_height_fraction", 0.031))
    if wood_only:  # twigs without their leaves' envelope are shorter
        fraction = float(cfg.get("wood_prune_height_fraction") or fraction)
    length, method = prune_length(cfg.get("prune_length_m", 0.0), float(cfg.get("prune_voxels", 4.0)), c.voxel_m,
                                  height_m, fraction, max_m)
    if c.leaf_off:
        method += " (leaf-off)"
    pruned = prune(tree, length)
    curves = c.n_frozen > 0 and c.n_frozen >= float(cfg.get("min_curves", 0.0)) * len(c.points)
    if cfg.get("spur_leaf_share") is not None and curves:
        mask = leaf_mask()
        if mask is not None:
            point_leaf = mask[cKDTree(xyz).query(c.points)[1]]  # voxel means: nearest
            share = node_share(pruned.nodes, c.contracted, point_leaf)
            spur_m = float(cfg.get("spur_max_voxels") or np.inf) * c.voxel_m
            pruned = prune_spurs(pruned, share, float(cfg["spur_leaf_share"]), spur_m)
    return Skeleton(c, pruned, collapse(pruned), count_bifurcations(pruned, join_m), curve, length, method, join_m)


def leaf_off_cloud(cfg: Mapping, leaf_mask: Callable[[], np.ndarray | None]) -> bool:
    """The cloud is leaf-off (bare wood) when its leaf mask marks fewer than ``leafoff_share`` of its points
    (the default wood model: bare winter saplings 0.3-1.1 %, the needled conifer 28-36 %, leafy broadleaf 76-89 %).

    Every point of a leaf-off cloud is wood, and what differs is the freeze and the pruning. Its last twigs are
    chains of a few voxels (a 4-6 cm twig at 8 mm is 5-8 points): ten neighbours reach into the parent, their
    linearity falls under ``bare_freeze`` and the twig contracts into its parent; seven keep to the twig. With no
    leaves there are no leaf spurs to prune either, only contraction noise, and a height-scaled length (5 cm on a
    2.5 m sapling) cuts real twigs: the last twigs of a tall sapling are no longer than a small one's."""
    share = cfg.get("leafoff_share")
    if share is None:
        return False
    if isinstance(share, bool) or not isinstance(share, (int, float)):
        raise ValueError(f"leafoff_share must be a share of the points (a number) or null, not {share!r}")
    mask = leaf_mask()
    return mask is not None and len(mask) > 0 and float(np.mean(mask)) < float(share)


def contraction_points(xyz: np.ndarray, cfg: Mapping,
                       leaf_mask: Callable[[], np.ndarray | None]) -> tuple[np.ndarray, bool]:
    """The points to contract and whether they are the wood alone: with ``wood_contraction`` only the wood
    points (``~leaf``) of a leafy cloud (at least ``wood_leaf_share`` of its points leaf), else all of ``xyz``.

    In the Laplacian a wood point's neighbours include the leaves around it, so a leafy crown contracts to its
    envelope's axis, not the wood's; without the leaves the contraction sees the branches alone (a leaf-only
    twig has no wood to contract and makes no skeleton twig). A needled conifer (~30 % of its points leaf) loses
    whole needled twigs with its needles, a bare cloud has no leaves to drop: both contract every point."""
    if not cfg.get("wood_contraction"):
        return xyz, False
    mask = leaf_mask()
    if mask is None or np.mean(mask) < float(cfg.get("wood_leaf_share", 0.0)) or np.all(mask):
        return xyz, False
    return xyz[~mask], True


def leaf_points(xyz: np.ndarray, leaf_cfg: Mapping, height: Height,
                probabilities: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray | None:
    """(N,) leaf mask by the ``features`` rule's voxel wood model (smoothed ``P(wood) <=`` the model's threshold,
    :func:`leafwood.leaf_threshold`, or ``threshold``; ground is not leaf), or None where ``leaf_cfg`` names no
    voxel model. ``probabilities``: the cloud's :func:`leafwood.voxel_wood_probabilities` if already computed."""
    model_cfg = leaf_cfg.get("model") or {}
    if leaf_cfg.get("rule") != "features" or model_cfg.get("voxel_m") is None:
        return None
    model = voxel_model_from_config(model_cfg)
    p, raw, _ = probabilities or voxel_wood_probabilities(xyz, model, float(xyz[height.inliers, 2].min()),
                                                          height.top_z)
    threshold = leaf_cfg.get("threshold", "model")
    t = leaf_threshold(model, p, raw) if threshold == "model" else float(threshold)
    return np.nan_to_num(p, nan=np.inf) <= t


def prune_length(value, voxels: float, voxel_m: float, height_m: float | None = None,
                 height_fraction: float = 0.031, max_m: float | None = None) -> tuple[float, str]:
    """The twig pruning length: ``value`` m; for ``"auto"`` ``voxels`` × the contraction's voxel (a twig
    of a few voxels cannot be told from contraction noise; the voxel grows when ``max_points`` caps it);
    for ``"height"`` ``height_fraction`` × the sapling's height (scale-normalised: a sapling twice as tall
    has twigs twice as long, so the same share of its twigs is kept) but at most ``max_m`` (the last twigs of a
    tall sapling are no longer than a small one's: 4-7 cm on the synthetic 2.6 m one, under its 5.2 cm)."""
    if value == "auto":
        return voxels * voxel_m, f"auto: {voxels:g} x the {voxel_m * 1e3:.1f} mm contraction voxel"
    if value == "height":
        if height_m is None:
            raise ValueError("prune_length_m: height needs the sapling's height")
        length = height_fraction * height_m
        if max_m is not None and length > max_m:
            return float(max_m), f"height: {height_fraction:g} x the {height_m:.3f} m height, capped at {max_m:g} m"
        return length, f"height: {height_fraction:g} x the {height_m:.3f} m height"
    return float(value or 0.0), "given"


def finite_points(cloud: Cloud) -> tuple[Cloud, int]:
    """The cloud without non-finite points, and how many were dropped; InputError when unusable."""
    if len(cloud) == 0:
        raise InputError(None, "the cloud is empty")
    ok = np.all(np.isfinite(cloud.xyz), axis=1)
    if ok.sum() < MIN_POINTS:
        raise InputError(None, f"only {int(ok.sum())} finite points (of {len(cloud)}); need {MIN_POINTS}")
    return cloud.select(ok), int((~ok).sum())


def check_geometry(xyz: np.ndarray) -> None:
    """InputError for clouds with no vertical extent (a horizontal plane) or no area (collinear)."""
    s = np.linalg.svd(xyz - xyz.mean(axis=0), full_matrices=False, compute_uv=False)
    if s[1] <= 1e-9 * s[0]:
        raise InputError(None, "all points are collinear: there is no surface to skeletonise")
    if np.ptp(xyz[:, 2]) <= 1e-6 * max(np.ptp(xyz[:, 0]), np.ptp(xyz[:, 1]), 1e-9):
        raise InputError(None, "all points lie in a horizontal plane: no vertical extent, no sapling height")


def wood_features(xyz: np.ndarray, height: Height, knn=None) -> np.ndarray:
    """:func:`point_features` with the relative height taken over the outlier-free cloud (base to top)."""
    base = float(xyz[height.inliers, 2].min())
    return point_features(xyz, height_m=height.top_z - base, base_z=base, knn=knn)


def measure_traits(cloud: Cloud, cfg: Mapping | None = None, name: str = "cloud", progress: bool = False) -> Traits:
    """All traits of ``cloud`` with the ``configs/traits`` options ``cfg`` (defaults when None)."""
    cfg = dict(cfg or {})
    cloud, n_bad = finite_points(cloud)
    offset = cloud.xyz.mean(axis=0)
    xyz = cloud.xyz - offset
    check_geometry(xyz)
    seconds: dict[str, float] = {}

    t = time.perf_counter()
    hcfg = dict(cfg.get("height", {}))
    ground = cfg.get("ground_z")
    height = stem_height(xyz, None if ground is None else float(ground) - offset[2], **hcfg)
    seconds["height"] = time.perf_counter() - t

    lcfg = dict(cfg.get("leaf", {}))
    base_z = float(xyz[height.inliers, 2].min())
    voxel_cfg = (lcfg.get("model") or {}) if lcfg.get("rule") == "features" else {}
    # P(wood) of the voxel model, computed at most once: the accurate skeleton's leaf-off test and spur rule, the split
    wood_probabilities = cache(lambda: voxel_wood_probabilities(xyz, voxel_model_from_config(voxel_cfg), base_z,
                                                                height.top_z)
                               if voxel_cfg.get("voxel_m") is not None else None)

    t = time.perf_counter()
    try:
        acfg = cfg.get("accurate", ACCURATE)
        accurate = skeletonize(xyz, acfg, cfg.get("pruning_curve_m", (0.0,)), progress, height.height_m,
                               lambda: leaf_points(xyz, lcfg, height, wood_probabilities()))
        seconds["skeleton_accurate"] = time.perf_counter() - t
        t = time.perf_counter()
        over = skeletonize(xyz, cfg.get("segmentation", SEGMENTATION), (0.0,), progress)
    except ValueError as err:
        raise InputError(None, f"skeletonisation failed: {err}") from err
    seconds["skeleton_segmentation"] = time.perf_counter() - t

    t = time.perf_counter()
    contraction = (over.contraction.points, over.contraction.contracted)
    rule = lcfg.get("rule", "tip-radius")
    if rule == "subtree":
        length = lcfg.get("subtree_length_m", 0.2)
        fraction = float(lcfg.get("subtree_height_fraction", 0.24))
        leaf_wood = segment_subtrees(xyz, over.tree, contraction,
                                     fraction * height.height_m if length in (None, "height") else float(length),
                                     float(lcfg.get("min_bushiness", 1.6)))
        if length in (None, "height"):
            leaf_wood.radius_method = leaf_wood.radius_method.replace(
                "given", f"height: {fraction:g} x the {height.height_m:.3f} m height")
    elif rule == "tip-radius":
        radius = lcfg.get("radius_m", 0.012)
        leaf_wood = segment_leaves(xyz, over.tree, None if radius in (None, "data") else float(radius),
                                   contraction, float(lcfg.get("extent_quantile", 0.9)))
    elif rule == "features" and lcfg["model"].get("voxel_m") is not None:  # the source-invariant voxel model
        leaf_wood = segment_from_config(xyz, lcfg, base_z, height.top_z, over.tree, contraction,
                                        wood_probabilities())
    elif rule == "features":
        stages = [model_from_config(m) for m in lcfg["model"]["stages"]]
        knn = neighbours(xyz, max(CONTEXT_K))  # one query serves the features, the context and the smoothing
        features = wood_features(xyz, height, knn)
        if features.shape[1] != len(stages[0].names):
            raise ValueError(f"the wood model has {len(stages[0].names)} features, the cloud {features.shape[1]}")
        p_wood = smooth(cascade_probability(stages, features, xyz, knn[1]), xyz, int(lcfg.get("smooth_k", 8)),
                        int(lcfg.get("smooth_rounds", 2)), knn[1])
        threshold = lcfg.get("threshold", "model")
        threshold = float(lcfg["model"]["threshold"] if threshold == "model" else threshold)
        leaf_wood = segment_features(xyz, p_wood, threshold, over.tree, contraction,
                                     float(lcfg.get("leaf_off_length_m", 0.2)), float(lcfg.get("min_bushiness", 1.4)),
                                     f"features: P(wood) <= {threshold:.3f}, model {lcfg['model'].get('fitted_on')}")
    else:
        raise ValueError(f"unknown leaf rule {rule!r} (features, tip-radius or subtree)")
    labels = cloud.labels
    sweep = radius_sweep(leaf_wood, lcfg.get("sweep_m", [0.004, 0.008, 0.012, 0.02, 0.04, 0.08]), labels)
    seconds["segmentation"] = time.perf_counter() - t

    t = time.perf_counter()
    pcfg = dict(cfg.get("profile", {}))
    profile = vertical_profile(xyz[leaf_wood.leaf], height.ground_z, height.height_m, **pcfg)
    seconds["profile"] = time.perf_counter() - t
    scores = None if labels is None else wood_scores(leaf_wood.leaf, labels, other_pred=leaf_wood.other)
    return Traits(name, len(cloud), n_bad, offset, height, accurate, over, leaf_wood, profile, sweep,
                  seconds, scores)
