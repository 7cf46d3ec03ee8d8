"""COLMAP structure-from-motion on the images of one dome (pycolmap 4.x).

SIFT extraction with the known camera model and intrinsics (one COLMAP camera per rig camera),
sequential / exhaustive / spatial matching (spatial uses SLAM camera centres written as pose
priors), incremental mapping, and the largest model kept. The result ``Z^F`` lives in COLMAP's own
frame ``F`` with arbitrary scale; :mod:`sapling_jax.sfm.align` maps it into the metric map frame.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pycolmap

from sapling_jax.io.cameras import CameraModel
from sapling_jax.io.cloud import Cloud

log = logging.getLogger(__name__)

# CameraModel.model -> (COLMAP model, number of distortion coefficients COLMAP takes)
_COLMAP_MODELS = {"PINHOLE": ("PINHOLE", 0), "OPENCV": ("OPENCV", 4), "OPENCV_FISHEYE": ("OPENCV_FISHEYE", 4)}
MATCHERS = ("sequential", "exhaustive", "spatial")


@dataclass
class ColmapOptions:
    """CPU-bounded COLMAP settings (the defaults suit a dome of ~50–150 images on 2 cores).

    The defaults are more permissive than COLMAP's (SIFT ``peak_threshold`` 0.0067, initial pair
    100 inliers / 16°, absolute pose 30 inliers, ``max_H_inlier_ratio`` 0.8): under a canopy the
    texture is low and most matches lie on the ground, and a wrong registration is caught later by
    the robust Sim(3) fit against SLAM.

    ``matchers`` run in order and add to the same match database (COLMAP skips pairs already
    matched); ``"spatial"`` needs position priors. ``refine_intrinsics=False`` keeps the calibrated
    intrinsics fixed in bundle adjustment.

    Relaxed pass (off by default, ``relax_below_frac`` 0): when the first pass registers fewer than
    ``relax_below_frac`` of the images, the whole run is repeated with Lowe's ratio test at
    ``relaxed_max_ratio`` and RANSAC capped at ``relaxed_ransac_max_trials``, and the model with more
    images is kept. Measured on the plot preset's small saplings (192 × 144 px, ~300 SIFT keypoints, the
    lowest-ring images keep 15–27 verified matches at ratio 0.8): with ``relax_below_frac`` 0.9 COLMAP
    registers 98–100 % instead of 73–85 %, but the model is wrong: the images it adds (the lowest ring,
    cameras 0.05–0.25 m above the ground looking level: grazing ground and distant trees) land 0.25–1.3 m
    off the truth and bend the rest by 5–22 cm; after the Sim(3) to SLAM drops them, 0–1 more image per
    dome is kept, at ~3× the CPU. Hence off.
    """

    max_image_size: int = 640
    max_num_features: int = 2048
    num_threads: int = 2
    matchers: tuple[str, ...] = ("sequential", "spatial")
    sequential_overlap: int = 10
    spatial_max_neighbors: int = 20
    spatial_max_distance_m: float = 5.0
    peak_threshold: float = 0.001
    edge_threshold: float = 10.0
    first_octave: int = -1
    domain_size_pooling: bool = False
    estimate_affine_shape: bool = False
    max_ratio: float = 0.8
    guided_matching: bool = False
    ransac_max_trials: int = 10000
    min_num_inliers: int = 15
    init_min_num_inliers: int = 30
    init_min_tri_angle_deg: float = 6.0
    max_H_inlier_ratio: float = 0.99
    abs_pose_min_num_inliers: int = 12
    abs_pose_min_inlier_ratio: float = 0.25
    max_reg_trials: int = 3
    relax_below_frac: float = 0.0
    relaxed_max_ratio: float = 0.9
    relaxed_ransac_max_trials: int = 1000
    refine_intrinsics: bool = False
    min_model_size: int = 3
    seed: int = 0

    def __post_init__(self) -> None:
        self.matchers = tuple(self.matchers)
        unknown = set(self.matchers) - set(MATCHERS)
        if unknown or not self.matchers:
            raise ValueError(f"matchers must be a non-empty subset of {MATCHERS}, got {list(self.matchers)}")


@dataclass
class SfmModel:
    """The largest COLMAP model, indexed like the input images.

    Attributes:
        image_paths: the input images, in input order.
        registered: (N,) bool, True where COLMAP registered the image in the kept model.
        T_F_cam: (N, 4, 4) OpenCV camera → SfM frame ``F`` poses (NaN where not registered).
        points: sparse points in ``F`` (colours in [0, 1], ``fields["error"]`` reprojection error px).
        model_sizes: registered images of every model COLMAP built, largest first.
        reconstruction: the kept ``pycolmap.Reconstruction`` (for writing the aligned model).
        runtime_s: seconds per step (``extract``, ``match``, ``map``; ``relaxed_pass`` when it ran).
        relaxed: True when the kept model comes from the relaxed pass (:class:`ColmapOptions`).
    """

    image_paths: list[Path]
    registered: np.ndarray
    T_F_cam: np.ndarray
    points: Cloud
    model_sizes: list[int]
    reconstruction: pycolmap.Reconstruction | None = None
    runtime_s: dict = field(default_factory=dict)
    relaxed: bool = False

    @property
    def n_images(self) -> int:
        return len(self.image_paths)

    @property
    def n_registered(self) -> int:
        return int(self.registered.sum())


def colmap_camera(cam: CameraModel) -> tuple[str, str]:
    """COLMAP model name and its comma-separated parameter string for a :class:`CameraModel`."""
    if cam.model not in _COLMAP_MODELS:
        raise ValueError(f"camera model {cam.model!r} not supported (use one of {sorted(_COLMAP_MODELS)})")
    name, n_dist = _COLMAP_MODELS[cam.model]
    dist = np.zeros(n_dist)
    dist[: min(n_dist, len(cam.dist))] = cam.dist[:n_dist]
    if cam.model == "OPENCV" and len(cam.dist) > 4 and np.any(cam.dist[4:] != 0):
        name = "FULL_OPENCV"  # k1 k2 p1 p2 k3 k4 k5 k6
        dist = np.zeros(8)
        dist[: len(cam.dist)] = cam.dist[:8]
    params = np.r_[cam.fx, cam.fy, cam.cx, cam.cy, dist]
    return name, ",".join(f"{p:.17g}" for p in params)


def _link_images(image_paths: list[Path], groups: list[str], root: Path) -> list[str]:
    """Symlink the images under ``root/<group>/`` so names are unique and relative; return the names."""
    names = []
    for p, g in zip(image_paths, groups):
        name = f"{g}/{p.name}"
        link = root / name
        link.parent.mkdir(parents=True, exist_ok=True)
        if link.is_symlink() or link.exists():
            link.unlink()
        os.symlink(p.resolve(), link)
        names.append(name)
    if len(set(names)) != len(names):
        raise ValueError("two images of the same camera share a file name")
    return names


def run_colmap(
    image_paths: list[Path],
    workdir: Path,
    cameras: list[CameraModel] | None = None,
    groups: list[str] | None = None,
    opts: ColmapOptions | None = None,
    position_priors: np.ndarray | None = None,
    mask_paths: list[Path] | None = None,
) -> SfmModel:
    """Run COLMAP (extract → match → incremental map) on ``image_paths``; keep the largest model.

    When that registers fewer than ``opts.relax_below_frac`` of the images, repeat it in
    ``workdir/relaxed`` with the relaxed ratio test (:class:`ColmapOptions`) and keep the model with
    more registered images.

    Args:
        image_paths: the images (any folders; they are symlinked into ``workdir/images``).
        workdir: scratch folder for the database and the models (created; reused files replaced).
        cameras: per-image intrinsics; images of one ``group`` share one COLMAP camera. None lets
            COLMAP estimate a SIMPLE_RADIAL camera per group (intrinsics then always refined).
        groups: per-image rig camera name (``"cam0"``, …); default one group.
        opts: :class:`ColmapOptions`.
        position_priors: (N, 3) camera centres (e.g. SLAM, metres) for ``"spatial"`` matching;
            rows with NaN get no prior.
        mask_paths: optional per-image masks (non-zero = use), any image format COLMAP reads.
    """
    opts = opts or ColmapOptions()
    model = _run_once(image_paths, workdir, cameras, groups, opts, position_priors, mask_paths)
    if model.n_registered >= opts.relax_below_frac * model.n_images or opts.max_ratio >= opts.relaxed_max_ratio:
        return model
    t0 = time.perf_counter()
    relaxed_opts = replace(opts, max_ratio=opts.relaxed_max_ratio, ransac_max_trials=opts.relaxed_ransac_max_trials)
    relaxed = _run_once(image_paths, Path(workdir) / "relaxed", cameras, groups, relaxed_opts, position_priors,
                        mask_paths)
    log.info("COLMAP relaxed pass (ratio %.2f): %d -> %d of %d images registered", opts.relaxed_max_ratio,
             model.n_registered, relaxed.n_registered, model.n_images)
    best = relaxed if relaxed.n_registered > model.n_registered else model
    best.relaxed = best is relaxed
    best.runtime_s = dict(model.runtime_s, relaxed_pass=time.perf_counter() - t0)
    return best


def _run_once(
    image_paths: list[Path],
    workdir: Path,
    cameras: list[CameraModel] | None = None,
    groups: list[str] | None = None,
    opts: ColmapOptions | None = None,
    position_priors: np.ndarray | None = None,
    mask_paths: list[Path] | None = None,
) -> SfmModel:
    """One COLMAP run with ``opts`` (see :func:`run_colmap`)."""
    image_paths = [Path(p) for p in image_paths]
    n = len(image_paths)
    groups = ["cam0"] * n if groups is None else list(groups)
    if len(groups) != n or (cameras is not None and len(cameras) != n):
        raise ValueError(f"{n} images but {len(groups)} groups / {None if cameras is None else len(cameras)} cameras")
    if "spatial" in opts.matchers and position_priors is None:
        raise ValueError("spatial matching needs position_priors")
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    names = _link_images(image_paths, groups, workdir / "images")
    mask_root = None
    if mask_paths is not None:
        mask_root = workdir / "masks"
        for name, m in zip(names, mask_paths):  # COLMAP looks for <mask_path>/<image name>.png
            link = mask_root / f"{name}.png"
            link.parent.mkdir(parents=True, exist_ok=True)
            if link.is_symlink() or link.exists():
                link.unlink()
            os.symlink(Path(m).resolve(), link)
    db_path = workdir / "database.db"
    for stale in (db_path, workdir / "database.db-wal", workdir / "database.db-shm"):
        stale.unlink(missing_ok=True)
    pycolmap.set_random_seed(opts.seed)
    runtime: dict[str, float] = {}

    t0 = time.perf_counter()
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.max_image_size = opts.max_image_size
    extraction.num_threads = opts.num_threads
    extraction.use_gpu = False
    extraction.sift.max_num_features = opts.max_num_features
    extraction.sift.peak_threshold = opts.peak_threshold
    extraction.sift.edge_threshold = opts.edge_threshold
    extraction.sift.first_octave = opts.first_octave
    extraction.sift.domain_size_pooling = opts.domain_size_pooling
    extraction.sift.estimate_affine_shape = opts.estimate_affine_shape
    for g in dict.fromkeys(groups):
        idx = [i for i in range(n) if groups[i] == g]
        reader = pycolmap.ImageReaderOptions()
        if cameras is not None:
            reader.camera_model, reader.camera_params = colmap_camera(cameras[idx[0]])
        if mask_root is not None:
            reader.mask_path = str(mask_root)
        pycolmap.extract_features(db_path, workdir / "images", image_names=[names[i] for i in idx],
                                  camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                                  extraction_options=extraction, device=pycolmap.Device.cpu)
    runtime["extract"] = time.perf_counter() - t0

    if position_priors is not None:
        _write_position_priors(db_path, names, np.asarray(position_priors, dtype=np.float64))

    t0 = time.perf_counter()
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = opts.num_threads
    matching.use_gpu = False
    matching.guided_matching = opts.guided_matching
    matching.sift.max_ratio = opts.max_ratio
    verification = pycolmap.TwoViewGeometryOptions()
    verification.min_num_inliers = opts.min_num_inliers
    verification.max_H_inlier_ratio = opts.max_H_inlier_ratio
    verification.ransac.random_seed = opts.seed
    verification.ransac.max_num_trials = opts.ransac_max_trials
    for matcher in opts.matchers:
        if matcher == "sequential":
            pairing = pycolmap.SequentialPairingOptions()
            pairing.overlap = opts.sequential_overlap
            pairing.loop_detection = False  # needs a downloaded vocabulary tree
            pairing.num_threads = opts.num_threads
            pycolmap.match_sequential(db_path, matching, pairing, verification, device=pycolmap.Device.cpu)
        elif matcher == "exhaustive":
            pycolmap.match_exhaustive(db_path, matching, pycolmap.ExhaustivePairingOptions(), verification,
                                      device=pycolmap.Device.cpu)
        else:
            pairing = pycolmap.SpatialPairingOptions()
            pairing.ignore_z = False
            pairing.max_num_neighbors = opts.spatial_max_neighbors
            pairing.max_distance = opts.spatial_max_distance_m
            pairing.num_threads = opts.num_threads
            pycolmap.match_spatial(db_path, matching, pairing, verification, device=pycolmap.Device.cpu)
    runtime["match"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.num_threads = opts.num_threads
    mapping.random_seed = opts.seed
    mapping.min_model_size = opts.min_model_size
    mapping.min_num_matches = opts.min_num_inliers
    mapping.mapper.init_min_num_inliers = opts.init_min_num_inliers
    mapping.mapper.init_min_tri_angle = opts.init_min_tri_angle_deg
    mapping.mapper.abs_pose_min_num_inliers = opts.abs_pose_min_num_inliers
    mapping.mapper.abs_pose_min_inlier_ratio = opts.abs_pose_min_inlier_ratio
    mapping.mapper.max_reg_trials = opts.max_reg_trials
    fixed = cameras is not None and not opts.refine_intrinsics
    mapping.ba_refine_focal_length = not fixed
    mapping.ba_refine_extra_params = not fixed
    mapping.ba_refine_principal_point = False
    mapping.mapper.abs_pose_refine_focal_length = not fixed
    mapping.mapper.abs_pose_refine_extra_params = not fixed
    models_dir = workdir / "models"
    models_dir.mkdir(exist_ok=True)
    models = pycolmap.incremental_mapping(db_path, workdir / "images", models_dir, mapping)
    runtime["map"] = time.perf_counter() - t0
    return _largest_model(models, names, image_paths, runtime)


def _write_position_priors(db_path: Path, names: list[str], centres: np.ndarray) -> None:
    """Store camera centres as CARTESIAN pose priors keyed by each image's data id."""
    db = pycolmap.Database.open(db_path)
    try:
        by_name = {im.name: im for im in db.read_all_images()}
        for name, c in zip(names, centres):
            if not np.all(np.isfinite(c)):
                continue
            prior = pycolmap.PosePrior()
            prior.position = c
            prior.coordinate_system = pycolmap.PosePriorCoordinateSystem.CARTESIAN
            prior.corr_data_id = by_name[name].data_id
            db.write_pose_prior(prior)
    finally:
        db.close()


def _largest_model(models: dict, names: list[str], image_paths: list[Path], runtime: dict) -> SfmModel:
    n = len(names)
    T = np.full((n, 4, 4), np.nan)
    registered = np.zeros(n, bool)
    recs = sorted(models.values(), key=lambda r: r.num_reg_images(), reverse=True)
    sizes = [int(r.num_reg_images()) for r in recs]
    if not recs:
        log.warning("COLMAP built no model from %d images", n)
        return SfmModel(image_paths, registered, T, Cloud(np.zeros((0, 3))), sizes, None, runtime)
    rec = recs[0]
    index = {name: i for i, name in enumerate(names)}
    for image in rec.images.values():
        if not image.has_pose:
            continue
        i = index[image.name]
        T_cam_F = np.eye(4)
        T_cam_F[:3] = image.cam_from_world().matrix()
        T[i] = np.linalg.inv(T_cam_F)
        registered[i] = True
    pts = list(rec.points3D.values())
    xyz = np.array([p.xyz for p in pts]).reshape(-1, 3)
    rgb = np.array([p.color for p in pts], dtype=np.float32).reshape(-1, 3) / 255.0
    err = np.array([p.error for p in pts], dtype=np.float64).reshape(-1)
    points = Cloud(xyz, rgb=rgb, fields={"error": err})
    log.info("COLMAP: %d models %s, kept %d/%d images, %d points", len(recs), sizes, registered.sum(), n, len(xyz))
    return SfmModel(image_paths, registered, T, points, sizes, rec, runtime)


def aligned_reconstruction(rec: pycolmap.Reconstruction, S_M_F: np.ndarray) -> pycolmap.Reconstruction:
    """A copy of ``rec`` with every camera and point mapped by the Sim(3) ``S_M_F`` (4×4, ``[[sR, t], 0 1]``)."""
    S_M_F = np.asarray(S_M_F, dtype=np.float64)
    s = float(np.cbrt(np.linalg.det(S_M_F[:3, :3])))
    out = pycolmap.Reconstruction(rec)
    out.transform(pycolmap.Sim3d(s, pycolmap.Rotation3d(S_M_F[:3, :3] / s), S_M_F[:3, 3]))
    return out
