"""Loose coupling end to end: COLMAP on a dome's images, Sim(3) into the map frame, :class:`Frames` out.

Three entry points, one result type:

* :func:`run_dome` — images of a dome + rig calibration + SLAM trajectory → ``Z^{M}`` (metres, map frame);
* :func:`run_reference` — any posed capture: COLMAP on its images, aligned to the reference poses;
* :func:`slam_frames` — no COLMAP: the SLAM camera poses ``T_M_base · T_base_cam`` straight into frames
  (the baseline of the loose-vs-joint coupling ablation).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from sapling_jax.geometry import DegenerateError
from sapling_jax.geometry.sim3 import sim3_transform_points
from sapling_jax.io import image_name_to_ns
from sapling_jax.io.cameras import CameraModel, RigCalibration
from sapling_jax.io.cloud import Cloud
from sapling_jax.io.errors import InputError
from sapling_jax.io.frames import Frames
from sapling_jax.io.stamps import NS_PER_S
from sapling_jax.io.trajectory import Trajectory
from sapling_jax.sfm.align import Alignment, align_to_slam, apply_to_poses, rotation_errors_deg, scene_extent
from sapling_jax.sfm.associate import INTERPOLATIONS, slam_camera_poses
from sapling_jax.sfm.colmap import ColmapOptions, SfmModel, run_colmap
from sapling_jax.sfm.dome import dome_centre, in_view, object_aabb

log = logging.getLogger(__name__)


@dataclass
class SfmConfig:
    """Settings of the SfM stage (the ``sfm`` Hydra group mirrors these keys).

    ``max_gap_s``: an image needs SLAM poses at most this far apart around its stamp.
    ``interpolation``: SLAM base positions between poses, ``"cubic"`` (Hermite, central-difference
    velocities) or ``"linear"`` (:mod:`.associate`; the chord of a circling walk shrinks the dome).
    ``min_registered_frac``: below it the stage fails unless ``allow_partial``.
    ``inlier_threshold_m``: Umeyama inlier distance in map metres (None: ``inlier_threshold_rel`` × the
    reference's scene size, for references of unknown scale). ``warn_rmse_m``: warn above this
    aligned RMSE (the Oxford Spires recipe's 0.1 m). ``mad_k``: tighten the inlier threshold to
    ``mad_k`` × the MAD spread of the first fit's residuals (:func:`.align.align_to_slam`; None: fixed).
    ``drop_outliers``: leave registered
    images that are outliers out of the frames (a wrong registration or a bad SLAM stamp; either way
    the pose is not trustworthy).
    """

    colmap: ColmapOptions = field(default_factory=ColmapOptions)
    max_gap_s: float = 1.0
    interpolation: str = "cubic"
    min_images: int = 5
    min_registered_frac: float = 0.5
    allow_partial: bool = False
    inlier_threshold_m: float | None = 0.1
    inlier_threshold_rel: float = 0.05
    ransac_iterations: int = 1000
    mad_k: float | None = 3.0
    min_spread: float = 0.01
    warn_rmse_m: float = 0.1
    drop_outliers: bool = True
    aabb_margin_m: float = 0.05

    def __post_init__(self) -> None:
        if self.interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation must be one of {list(INTERPOLATIONS)}, got {self.interpolation!r}")
        if self.mad_k is not None and not self.mad_k > 0:
            raise ValueError(f"mad_k must be positive or null, got {self.mad_k!r}")

    @classmethod
    def from_dict(cls, d) -> SfmConfig:
        """From a plain dict / OmegaConf node; ``colmap`` is a nested dict of :class:`ColmapOptions`."""
        if isinstance(d, SfmConfig):
            return d
        d = dict(d)
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown sfm settings {sorted(unknown)}")
        colmap = d.pop("colmap", None) or {}
        colmap = colmap if isinstance(colmap, ColmapOptions) else ColmapOptions(**dict(colmap))
        return cls(colmap=colmap, **d)


@dataclass
class SfmResult:
    """Posed frames in the target frame and what it took to get them.

    Attributes:
        frames: the registered images (all with a SLAM pose in :func:`slam_frames`), OpenCV
            ``T_frame_cam`` re-centred by ``frames.offset``.
        S_M_F: 4×4 Sim(3) from the SfM frame to the target frame (identity without COLMAP).
        points: sparse SfM points in the target frame (absolute coordinates), empty without COLMAP.
        T_ref_cam: (len(frames), 4, 4) reference (SLAM) camera poses, NaN where none (absolute).
        inliers: (len(frames),) bool, images whose centre was an Umeyama inlier.
        stats: the ``sfm.json`` summary.
        model: the COLMAP model (in ``F``) or None.
    """

    frames: Frames
    S_M_F: np.ndarray
    points: Cloud
    T_ref_cam: np.ndarray
    inliers: np.ndarray
    stats: dict
    model: SfmModel | None = None

    @property
    def centres_ref(self) -> np.ndarray:
        """(len(frames), 3) reference camera centres, NaN where none (absolute)."""
        return self.T_ref_cam[:, :3, 3]

    def reference_frames(self) -> Frames:
        """The frames at their reference (SLAM) poses, those without one left out: ``y_k`` of the joint coupling."""
        ok = np.isfinite(self.T_ref_cam).all(axis=(1, 2))
        return self.frames.subset(ok).with_poses(self.T_ref_cam[ok])

    @property
    def sim3(self) -> np.ndarray:
        """``S_M_F`` under the name ``sfm.json`` uses."""
        return self.S_M_F


def _check_count(n: int, cfg: SfmConfig, where: Path | str) -> None:
    if n < cfg.min_images:
        raise InputError(where, f"too few images for SfM: {n} < min_images={cfg.min_images}")


def _check_registration(model: SfmModel, cfg: SfmConfig, where: Path | str) -> list[str]:
    rate = model.n_registered / max(model.n_images, 1)
    if rate >= cfg.min_registered_frac:
        return []
    msg = (f"COLMAP registered {model.n_registered}/{model.n_images} images ({100 * rate:.1f} % < "
           f"{100 * cfg.min_registered_frac:.0f} %; models {model.model_sizes})")
    if not cfg.allow_partial:
        raise InputError(where, f"{msg}; set allow_partial=true to keep the partial model")
    log.warning("%s — kept because allow_partial=true", msg)
    return [msg]


def _aligned_result(
    model: SfmModel,
    T_ref_cam: np.ndarray,
    cameras: list[CameraModel],
    t_ns: np.ndarray,
    cfg: SfmConfig,
    where: Path | str,
    frame: str,
    offset: np.ndarray | None = None,
    warnings: list[str] | None = None,
    **frames_kw,
) -> SfmResult:
    """Align the registered SfM cameras to the reference poses ``T_ref_cam`` (N, 4, 4; NaN = none)."""
    warnings = list(warnings or []) + _check_registration(model, cfg, where)
    reg = model.registered
    has_ref = np.all(np.isfinite(T_ref_cam.reshape(len(T_ref_cam), -1)), axis=1)
    pairs = reg & has_ref
    if pairs.sum() < 3:
        raise InputError(where, f"only {int(pairs.sum())} registered images have a reference pose "
                                f"({model.n_registered} registered, {int(has_ref.sum())} with a pose); need 3")
    try:
        al: Alignment = align_to_slam(model.T_F_cam[pairs], T_ref_cam[pairs], cfg.inlier_threshold_m,
                                      cfg.inlier_threshold_rel, cfg.ransac_iterations, cfg.colmap.seed,
                                      cfg.min_spread, cfg.mad_k)
    except DegenerateError as err:
        raise InputError(where, f"cannot align SfM to the reference poses: {err}") from None
    inlier = np.zeros(len(reg), bool)
    inlier[np.flatnonzero(pairs)[al.inliers]] = True
    outlier = pairs & ~inlier  # registered, with a reference pose, but inconsistent with it
    keep = reg & ~outlier if cfg.drop_outliers else reg
    if outlier.any():
        names = [model.image_paths[i].name for i in np.flatnonzero(outlier)]
        warnings.append(f"{len(names)} registered images disagree with their reference pose by more than "
                        f"{al.threshold_m:.3g}" + (" and were dropped" if cfg.drop_outliers else "")
                        + f" (first: {', '.join(names[:3])})")
        log.warning(warnings[-1])
    idx = np.flatnonzero(keep)
    T_M_cam = apply_to_poses(al.S_M_F, model.T_F_cam[idx])
    centres = T_M_cam[:, :3, 3]
    points = Cloud(np.zeros((0, 3)))
    if model.points is not None and len(model.points):
        points = Cloud(sim3_transform_points(al.S_M_F, model.points.xyz), model.points.rgb,
                       fields=dict(model.points.fields))
    offset = centres.mean(0) if offset is None else np.asarray(offset, dtype=np.float64)
    T_local = T_M_cam.copy()
    T_local[:, :3, 3] -= offset
    cams = [cameras[i] for i in idx]
    box = object_aabb(points.xyz - offset, T_local, cams, cfg.aabb_margin_m)
    frames = Frames([model.image_paths[i] for i in idx], cams, T_local, t_ns[idx], offset, frame, box, **frames_kw)
    rot = rotation_errors_deg(apply_to_poses(al.S_M_F, model.T_F_cam[inlier]), T_ref_cam[inlier])
    ref_centres = T_ref_cam[:, :3, 3]
    extent = scene_extent(ref_centres[pairs])
    if al.rmse_m > cfg.warn_rmse_m and cfg.inlier_threshold_m is not None:
        warnings.append(f"aligned camera-centre RMSE {al.rmse_m:.3f} m > {cfg.warn_rmse_m} m")
        log.warning(warnings[-1])
    stats = {
        "n_images": model.n_images,
        "n_registered": model.n_registered,
        "registration_rate": model.n_registered / max(model.n_images, 1),
        "n_with_reference_pose": int(has_ref.sum()),
        "n_aligned_pairs": int(pairs.sum()),
        "n_inliers": al.n_inliers,
        "scale": al.scale,
        "sim3": al.S_M_F,
        "align_rmse_m": al.rmse_m,
        "align_median_m": al.median_m,
        "align_max_m": float(al.residuals_m[al.inliers].max()),
        "align_rmse_rel": al.rmse_m / extent if extent > 0 else float("nan"),
        "scene_extent_m": extent,
        "inlier_threshold": al.threshold_m,
        "n_kept": len(idx),
        "n_dropped_outliers": int((reg & ~keep).sum()),
        "rot_median_deg": float(np.median(rot)),
        "rot_max_deg": float(np.max(rot)),
        "n_models": len(model.model_sizes),
        "model_sizes": model.model_sizes,
        "colmap_relaxed_pass": model.relaxed,
        "n_points": len(points),
        "runtime_s": model.runtime_s,
        "offset": offset,
        "frame": frame,
        "warnings": warnings,
    }
    log.info("SfM: %d/%d registered, scale %.4g, RMSE %.4g (%d inliers), rot median %.3g deg", model.n_registered,
             model.n_images, al.scale, al.rmse_m, al.n_inliers, stats["rot_median_deg"])
    return SfmResult(frames, al.S_M_F, points, T_ref_cam[idx], inlier[idx], stats, model)


def _flatten(images: dict[str, list[Path]], calibration: RigCalibration):
    """Per-image (path, camera name) in rig order, time-sorted within a camera (sequential matching)."""
    paths, groups, t_ns = [], [], []
    for cam in sorted(images):
        if cam not in calibration.cameras:
            raise InputError(None, f"images of camera {cam!r} but the calibration has {sorted(calibration.cameras)}")
        for t, p in sorted((image_name_to_ns(p), Path(p)) for p in images[cam]):
            paths.append(p)
            groups.append(cam)
            t_ns.append(t)
    return paths, groups, np.asarray(t_ns, dtype=np.int64)


def _slam_poses(paths, groups, t_ns, calibration, trajectory, cfg):
    T_base_cam = np.stack([calibration.T_base_cam[g] for g in groups]) if groups else np.zeros((0, 4, 4))
    T_M_cam, valid = slam_camera_poses(trajectory, T_base_cam, t_ns, int(round(cfg.max_gap_s * NS_PER_S)),
                                      cfg.interpolation)
    warnings = []
    if not np.all(valid):
        bad = [paths[i].name for i in np.flatnonzero(~valid)]
        warnings.append(f"{len(bad)}/{len(paths)} images have no SLAM pose within {cfg.max_gap_s} s "
                        f"(first: {', '.join(bad[:3])})")
        log.warning(warnings[-1])
    return T_M_cam, valid, warnings


def _dome_images(images, calibration, trajectory, cfg: SfmConfig, centre_M):
    paths, groups, t_ns = _flatten(images, calibration)
    where = paths[0].parent if paths else "<dome>"
    _check_count(len(paths), cfg, where)
    T_M_cam, valid, warnings = _slam_poses(paths, groups, t_ns, calibration, trajectory, cfg)
    if isinstance(centre_M, str):
        if centre_M != "auto":
            raise ValueError(f"centre_M must be a point, 'auto' or None, got {centre_M!r}")
        centre_M = dome_centre(T_M_cam[valid]) if valid.sum() >= 3 else None
        log.info("dome centre from the SLAM optical axes: %s", None if centre_M is None else np.round(centre_M, 3))
    if centre_M is not None:
        keep = ~valid | in_view(np.where(valid[:, None, None], T_M_cam, np.eye(4)),
                                [calibration.cameras[g] for g in groups], centre_M)
        log.info("%d/%d images see the dome centre", int(keep.sum()), len(keep))
        paths, groups = [p for p, k in zip(paths, keep) if k], [g for g, k in zip(groups, keep) if k]
        t_ns, T_M_cam, valid = t_ns[keep], T_M_cam[keep], valid[keep]
        _check_count(len(paths), cfg, where)
    return paths, groups, t_ns, T_M_cam, valid, warnings


def run_dome(
    images: dict[str, list[Path]],
    calibration: RigCalibration,
    trajectory: Trajectory,
    cfg: SfmConfig | dict,
    workdir: Path,
    T_E_M: np.ndarray | None = None,
    epsg: int | None = None,
    meta: dict | None = None,
    centre_M: np.ndarray | str | None = None,
) -> SfmResult:
    """COLMAP on one dome and its Sim(3) into the SLAM map frame: poses ``Z^{M}`` in metres.

    ``images`` maps rig camera names to image paths named ``<sec>.<nsec>.jpg``; ``trajectory`` holds
    ``T_M_base`` (the session's or the merged map's); the SLAM camera centres also steer spatial
    matching. Images without a SLAM pose are still reconstructed but not used for the fit. With
    ``centre_M`` (the sapling; ``"auto"``: :func:`dome_centre` of the SLAM cameras) only images whose
    SLAM camera sees it are kept (and those without a pose).
    """
    cfg = SfmConfig.from_dict(cfg)
    paths, groups, t_ns, T_M_cam_slam, valid, warnings = _dome_images(images, calibration, trajectory, cfg,
                                                                      centre_M)
    where = paths[0].parent if paths else "<dome>"
    if valid.sum() < 3:
        raise InputError(where, f"only {int(valid.sum())}/{len(paths)} images have a SLAM pose within "
                                f"{cfg.max_gap_s} s of the trajectory ({len(trajectory)} poses); need 3")
    cameras = [calibration.cameras[g] for g in groups]
    t0 = time.perf_counter()
    model = run_colmap(paths, workdir, cameras, groups, cfg.colmap, position_priors=T_M_cam_slam[:, :3, 3])
    res = _aligned_result(model, T_M_cam_slam, cameras, t_ns, cfg, where, trajectory.frame or "M", warnings=warnings,
                          epsg=epsg, T_E_frame=T_E_M, meta=dict(meta or {}, source="colmap+umeyama"))
    res.stats.update(mode="dome", n_no_slam_pose=int((~valid).sum()), runtime_total_s=time.perf_counter() - t0)
    return res


def run_reference(
    image_paths: list[Path], reference: Frames, cfg: SfmConfig | dict, workdir: Path, where: Path | str = "<reference>"
) -> SfmResult:
    """COLMAP on ``image_paths`` aligned to the poses of ``reference`` (matched by file name).

    The reference's intrinsics are used (fixed unless ``colmap.refine_intrinsics``); the result keeps
    the reference's frame and offset, so its poses compare directly with the reference's.
    """
    cfg = SfmConfig.from_dict(cfg)
    image_paths = sorted(Path(p) for p in image_paths)
    _check_count(len(image_paths), cfg, where)
    by_name = {p.name: i for i, p in enumerate(reference.image_paths)}
    if len(by_name) != len(reference):
        raise InputError(where, "reference frames share file names; cannot match images by name")
    idx = np.array([by_name.get(p.name, -1) for p in image_paths])
    if np.all(idx < 0):
        raise InputError(where, f"none of the {len(image_paths)} images is in the reference "
                                f"(e.g. {image_paths[0].name} vs {reference.image_paths[0].name})")
    T_ref = np.full((len(image_paths), 4, 4), np.nan)
    T_ref[idx >= 0] = reference.T_frame_cam[idx[idx >= 0]]
    T_ref[:, :3, 3] += reference.offset
    fallback = reference.cameras[0]
    cameras = [reference.cameras[i] if i >= 0 else fallback for i in idx]
    # spatial pairing takes metric distances, which a reference of unknown scale does not have
    matchers = tuple(m if m != "spatial" else "exhaustive" for m in cfg.colmap.matchers)
    colmap_opts = ColmapOptions(**{**vars(cfg.colmap), "matchers": tuple(dict.fromkeys(matchers))})
    t0 = time.perf_counter()
    # one COLMAP camera per distinct intrinsics of the reference
    keys = [(c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.model, tuple(c.dist)) for c in cameras]
    groups = [f"cam{list(dict.fromkeys(keys)).index(k)}" for k in keys]
    model = run_colmap(image_paths, workdir, cameras, groups, colmap_opts)
    warnings = []
    if np.any(idx < 0):
        warnings.append(f"{int((idx < 0).sum())}/{len(idx)} images have no reference pose")
    res = _aligned_result(model, T_ref, cameras, np.zeros(len(image_paths), np.int64), cfg, where,
                          reference.frame or "reference", offset=reference.offset, warnings=warnings,
                          epsg=reference.epsg, T_E_frame=reference.T_E_frame,
                          meta=dict(reference.meta, source="colmap+umeyama(reference)"))
    res.stats.update(mode="reference", n_no_slam_pose=int((idx < 0).sum()), runtime_total_s=time.perf_counter() - t0)
    return res


def slam_frames(
    images: dict[str, list[Path]],
    calibration: RigCalibration,
    trajectory: Trajectory,
    cfg: SfmConfig | dict,
    T_E_M: np.ndarray | None = None,
    epsg: int | None = None,
    meta: dict | None = None,
    centre_M: np.ndarray | str | None = None,
    points_M: np.ndarray | None = None,
) -> SfmResult:
    """No COLMAP: frames posed by ``T_M_base(t) · T_base_cam`` alone (images without a SLAM pose dropped).

    ``points_M``: map points around the dome (the session's LiDAR scans, :func:`.dome.scans_in_map`) that
    give the box its ground and crown like SfM's sparse points do; without them the box spans the
    visible column within ``±2 r`` of the cameras' height, well below the ground.
    """
    cfg = SfmConfig.from_dict(cfg)
    paths, groups, t_ns, T_M_cam, valid, warnings = _dome_images(images, calibration, trajectory, cfg, centre_M)
    where = paths[0].parent if paths else "<dome>"
    if valid.sum() < 1:
        raise InputError(where, f"none of the {len(paths)} images has a SLAM pose within {cfg.max_gap_s} s")
    idx = np.flatnonzero(valid)
    centres = T_M_cam[idx, :3, 3]
    offset = centres.mean(0)
    T_local = T_M_cam[idx].copy()
    T_local[:, :3, 3] -= offset
    cams = [calibration.cameras[groups[i]] for i in idx]
    pts = np.zeros((0, 3)) if points_M is None else np.asarray(points_M, np.float64).reshape(-1, 3) - offset
    box = object_aabb(pts[np.isfinite(pts).all(axis=1)], T_local, cams, cfg.aabb_margin_m)
    frames = Frames([paths[i] for i in idx], cams, T_local, t_ns[idx], offset, trajectory.frame or "M", box,
                    epsg=epsg, T_E_frame=T_E_M, meta=dict(meta or {}, source="slam"))
    stats = {"mode": "slam", "n_images": len(paths), "n_registered": len(idx),
             "registration_rate": len(idx) / len(paths), "n_no_slam_pose": int((~valid).sum()),
             "n_inliers": len(idx), "scale": 1.0, "sim3": np.eye(4), "align_rmse_m": 0.0, "align_median_m": 0.0,
             "offset": offset, "frame": frames.frame, "warnings": warnings}
    return SfmResult(frames, np.eye(4), Cloud(np.zeros((0, 3))), T_M_cam[idx], np.ones(len(idx), bool), stats,
                     None)
