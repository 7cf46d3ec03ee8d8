"""Scan-to-scan registration with open3d: FPFH + RANSAC (global), then point-to-plane or GICP ICP.

Everything returns ``T_target_source`` (maps source points into the target frame) plus the
open3d ``fitness`` (inlier ratio within ``max_corr``: higher is better) and inlier RMSE, which the
loop gates use, and the 6×6 information matrix in open3d's (R, t) order for the pose graph.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

reg = o3d.pipelines.registration


@dataclass
class RegistrationConfig:
    """Registration parameters (metres). ``method``: ``"point_to_plane"`` or ``"gicp"``; ``full_res_coarse_pass``:
    a full-resolution pass at ``max_corr_m`` between the coarse levels and the fine pass (needed from poor
    starts only: the coarse levels already bring a start from an odometry prediction within the fine radius)."""

    voxel_m: float = 0.3
    max_corr_m: float = 0.6
    fine_corr_m: float = 0.25
    method: str = "point_to_plane"
    icp_iterations: int = 30
    coarse_factors: tuple[float, ...] = (4.0, 2.0)
    ransac_iterations: int = 5_000
    ransac_confidence: float = 0.999
    normal_knn: int = 30
    fpfh_radius_factor: float = 5.0
    seed: int = 0
    full_res_coarse_pass: bool = True


@dataclass
class Registration:
    """A registration result: ``T_target_source``, ``fitness`` ∈ [0, 1], ``rmse_m``, information (R, t)."""

    T_target_source: np.ndarray
    fitness: float
    rmse_m: float
    information: np.ndarray
    n_corr: int
    stage: str = "icp"


@dataclass
class Prepared:
    """A voxel-downsampled cloud with normals and (lazily) FPFH features."""

    pcd: o3d.geometry.PointCloud
    fpfh: o3d.pipelines.registration.Feature | None = None
    coarse: dict = field(default_factory=dict)


def prepare(xyz: np.ndarray, cfg: RegistrationConfig, features: bool = True) -> Prepared:
    """Downsample to ``voxel_m``, estimate normals, and FPFH features (radius ``fpfh_radius_factor·voxel``)."""
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(xyz, np.float64).reshape(-1, 3)))
    pcd = pcd.voxel_down_sample(cfg.voxel_m)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * cfg.voxel_m, max_nn=cfg.normal_knn))
    p = Prepared(pcd)
    return with_features(p, cfg) if features else p


def with_features(p: Prepared, cfg: RegistrationConfig) -> Prepared:
    """Compute (once) the FPFH features of a prepared cloud — only global registration needs them."""
    if p.fpfh is None:
        p.fpfh = reg.compute_fpfh_feature(
            p.pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=cfg.fpfh_radius_factor * cfg.voxel_m, max_nn=100))
    return p


def global_registration(source: Prepared, target: Prepared, cfg: RegistrationConfig) -> Registration:
    """FPFH correspondences (mutual) + RANSAC over 3-point sets with edge-length and distance checkers."""
    source, target = with_features(source, cfg), with_features(target, cfg)
    o3d.utility.random.seed(cfg.seed)
    dist = 1.5 * cfg.voxel_m
    res = reg.registration_ransac_based_on_feature_matching(
        source.pcd, target.pcd, source.fpfh, target.fpfh, True, dist,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(dist)],
        reg.RANSACConvergenceCriteria(cfg.ransac_iterations, cfg.ransac_confidence))
    return Registration(np.asarray(res.transformation).copy(), float(res.fitness), float(res.inlier_rmse),
                        np.eye(6), len(res.correspondence_set), "ransac")


def refine(source: Prepared, target: Prepared, init: np.ndarray, cfg: RegistrationConfig) -> Registration:
    """Coarse-to-fine ICP from ``init``: clouds at ``coarse_factors × voxel`` with correspondence
    distance ``max_corr_m × factor`` (pulls in starts metres off), then ``max_corr_m`` (if
    ``full_res_coarse_pass``) and ``fine_corr_m`` at full resolution."""
    if cfg.method == "gicp":
        est = reg.TransformationEstimationForGeneralizedICP()
        run = reg.registration_generalized_icp
    elif cfg.method == "point_to_plane":
        est = reg.TransformationEstimationPointToPlane()
        run = reg.registration_icp
    else:
        raise ValueError(f"unknown ICP method {cfg.method!r} (use 'point_to_plane' or 'gicp')")
    crit = reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=cfg.icp_iterations)
    T = np.asarray(init, np.float64)
    for f in cfg.coarse_factors:
        src, tgt = _coarse(source, cfg.voxel_m * f), _coarse(target, cfg.voxel_m * f)
        T = np.asarray(run(src, tgt, cfg.max_corr_m * f, T, est, crit).transformation).copy()
    for d in (cfg.max_corr_m, cfg.fine_corr_m) if cfg.full_res_coarse_pass else (cfg.fine_corr_m,):
        res = run(source.pcd, target.pcd, d, T, est, crit)
        T = np.asarray(res.transformation).copy()
    info = reg.get_information_matrix_from_point_clouds(source.pcd, target.pcd, cfg.fine_corr_m, T)
    return Registration(T, float(res.fitness), float(res.inlier_rmse), np.asarray(info).copy(),
                        len(res.correspondence_set), "icp")


def _coarse(p: Prepared, voxel_m: float) -> o3d.geometry.PointCloud:
    if voxel_m not in p.coarse:
        pcd = p.pcd.voxel_down_sample(voxel_m)
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel_m, max_nn=30))
        p.coarse[voxel_m] = pcd
    return p.coarse[voxel_m]


def register(source: Prepared, target: Prepared, cfg: RegistrationConfig,
             inits: list[np.ndarray] | None = None, use_global: bool = True,
             good: Callable[[Registration], bool] | None = None) -> Registration:
    """Best ICP result (highest fitness, then lowest RMSE) over the initial guesses ``inits``; the
    FPFH + RANSAC estimate is tried as a further start (if ``use_global``) only when no start yields a
    result that ``good`` accepts — global registration is the expensive fallback."""
    results = [refine(source, target, np.asarray(T0, np.float64), cfg) for T0 in (inits or [np.eye(4)])]
    best = max(results, key=lambda r: (round(r.fitness, 3), -r.rmse_m))
    if use_global and (good is None or not good(best)):
        glob = refine(source, target, global_registration(with_features(source, cfg), with_features(target, cfg),
                                                          cfg).T_target_source, cfg)
        best = max([best, glob], key=lambda r: (round(r.fitness, 3), -r.rmse_m))
    return best
