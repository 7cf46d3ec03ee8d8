"""``sapling-jax train data=transforms.json out=DIR``: train the hash-grid NeRF of one sapling.

``data=PATH`` (a nerfstudio ``transforms.json`` or an LLFF folder with ``poses_bounds.npy``) is the
same as ``data.path=PATH``; ``data.downscale``, ``data.holdout_every`` and ``data.white_background``
set the images. Every ``data.holdout_every``-th image is held out (used by ``sapling-jax eval``).
Writes ``config.yaml``, ``checkpoints/``, ``tb/`` and ``train.json`` into ``out=``.

``coupling=joint`` (or ``slam_only``) learns the poses with the field (:mod:`sapling_jax.coupling`): it
needs the images' SLAM camera poses ``y_k``, ``data.slam`` (default ``transforms_slam.json`` beside the
data, as ``sapling-jax sfm`` writes it). Such a run also writes ``transforms.json`` (every frame at its
coupled pose; the run's ``config.yaml`` names it as ``data.path``, so eval and export use those poses,
the input is kept as ``data.input_path``) and ``coupling.json`` (learned Sim(3) correction, camera changes,
residuals to SLAM). ``coupling=loose`` (the default) trains on the data's poses as they are.

``nerf.lidar.session=DIR`` adds LiDAR line-of-sight supervision (:mod:`sapling_jax.nerf.lidar`): the session's
scans stamped in the transforms' ``[t_start_ns, t_end_ns]`` (``± nerf.lidar.margin_s``) are put into the
transforms' frame by ``nerf.lidar.trajectory`` (the merged trajectory ``T_M1_base``; default the session's own
``slam_poses.csv``) and kept as beams; ``nerf.loss.lidar_free/lidar_termination`` weight the losses and
``nerf.loss.depth`` a per-pixel depth loss on the same returns projected into the views. A missing folder or
trajectory, or no scan in the window, is an :class:`InputError`; scans with no beam through the box are logged and
the field is trained without them. ``nerf.loss.depth > 0`` without a LiDAR session is refused (it would do nothing).
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from sapling_jax.geometry.interpolate import interpolate_poses
from sapling_jax.io import InputError, read_llff, read_transforms_json, write_json, write_transforms_json
from sapling_jax.io.frames import Frames
from sapling_jax.io.scans import read_scans
from sapling_jax.io.trajectory import read_trajectory
from sapling_jax.nerf.data import check_frames, holdout_split, scaled_frames, scene_box
from sapling_jax.nerf.lidar import LidarRays, lidar_depth_maps, scan_rays
from sapling_jax.nerf.train import TrainingDiverged, train

log = logging.getLogger("sapling_jax.train")


def load_frames(path: str | Path) -> Frames:
    """Frames of a ``transforms.json`` or of an LLFF folder; checked (poses, box)."""
    path = Path(path)
    if path.is_dir():
        frames = read_llff(path) if (path / "poses_bounds.npy").exists() else read_transforms_json(
            path / "transforms.json")
    elif path.exists():
        frames = read_transforms_json(path)
    else:
        raise InputError(path, "data not found (a transforms.json or an LLFF folder)")
    check_frames(frames, str(path))
    return frames


def split_frames(frames: Frames, holdout_every: int) -> tuple[Frames, Frames]:
    train_idx, test_idx = holdout_split(len(frames), holdout_every)
    return frames.subset(train_idx), frames.subset(test_idx)


def enable_compile_cache(path: str | None, min_seconds: float = 0.0) -> None:
    """JAX's persistent compilation cache in ``path`` (``~`` expanded; None = off) for every compile that took at
    least ``min_seconds``. The train step, occupancy update and render programs are the same for every sapling
    of a preset (traced boxes, padded shapes, see :mod:`sapling_jax.nerf.train`), so they compile once per
    preset and bucket: for the next sapling, stage or process they are read back instead."""
    if not path:
        return
    import jax
    from jax.experimental.compilation_cache import compilation_cache as cc

    path = str(Path(path).expanduser())
    if jax.config.jax_compilation_cache_dir not in (None, path):
        cc.reset_cache()  # the cache binds its folder once: re-bind it to this one
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_seconds))


def load_coupling(cfg: DictConfig, frames: Frames):
    """The pose plug-in of ``cfg.coupling`` for the capture ``frames`` (None for ``loose``: fixed poses)."""
    from sapling_jax.coupling import CouplingConfig
    from sapling_jax.coupling.posed import joint_from_frames, match_poses

    if cfg.get("coupling") is None:
        return None
    d = OmegaConf.to_container(cfg.coupling, resolve=True)
    d["max_steps"] = int(cfg.train.max_steps)  # the pose schedules span the whole run
    try:
        ccfg = CouplingConfig.from_dict(d)
    except ValueError as err:
        raise InputError(None, f"coupling: {err}") from None
    if ccfg.mode == "loose":
        return None
    data = Path(cfg.data.path)
    slam_path = Path(cfg.data.slam) if cfg.data.get("slam") else (data if data.is_dir() else data.parent) / (
        "transforms_slam.json")
    if not slam_path.is_file():
        raise InputError(slam_path, f"coupling={ccfg.mode} needs the SLAM camera poses of the images (written by "
                                    "sapling-jax sfm; or set data.slam=PATH)")
    y, missing = match_poses(frames, read_transforms_json(slam_path, check_images=False))
    if missing:
        raise InputError(slam_path, f"no SLAM pose for {len(missing)} of {len(frames)} images, e.g. {missing[0]}")
    return joint_from_frames(ccfg, frames, y)


def write_coupling(out: Path, coupling, pose_params, frames: Frames, frames_train: Frames) -> None:
    """``transforms.json`` at the coupled poses and ``coupling.json`` (see the module docstring)."""
    from sapling_jax.coupling.posed import absolute_poses, coupled_frames, coupling_summary

    pp = {"sim3": {k: np.asarray(v) for k, v in pose_params["sim3"].items()}, "delta": np.asarray(pose_params["delta"])}
    write_transforms_json(out / "transforms.json", coupled_frames(coupling, pp, frames))
    write_json(out / "coupling.json", {**coupling_summary(coupling, pp, absolute_poses(frames_train)),
                                       "config": coupling.cfg.as_dict()})


def capture_window(frames: Frames, source) -> tuple[int, int]:
    """``[t_start_ns, t_end_ns]`` of the capture: the transforms' dome window, else its frames' stamps."""
    if frames.meta.get("t_start_ns") is not None and frames.meta.get("t_end_ns") is not None:
        return int(frames.meta["t_start_ns"]), int(frames.meta["t_end_ns"])
    t = frames.t_ns[frames.t_ns > 0]
    if len(t) == 0:
        raise InputError(source, "nerf.lidar.session needs the capture's time: no t_start_ns/t_end_ns and no frame "
                                 "time_ns")
    return int(t.min()), int(t.max())


def check_lidar_settings(cfg: DictConfig) -> None:
    """Refuse LiDAR settings that would silently do nothing or cannot run: negative loss weights, a margin < 0, an
    empty beam batch or sample budget, noise or ε factor < 0."""
    for k in ("lidar_free", "lidar_termination", "depth"):
        if float(cfg.nerf.loss.get(k, 0.0)) < 0:
            raise InputError(None, f"nerf.loss.{k} must be >= 0 (0 = off), got {cfg.nerf.loss[k]}")
    lcfg = cfg.nerf.get("lidar")
    if lcfg is None:
        return
    for k, low in (("margin_s", 0.0), ("range_sigma", 0.0), ("n_sigma", 0.0), ("batch", 1), ("budget", 1)):
        if float(lcfg[k]) < low:
            raise InputError(None, f"nerf.lidar.{k} must be >= {low}, got {lcfg[k]}")


def load_lidar(cfg: DictConfig, frames: Frames) -> LidarRays | None:
    """The beams of ``nerf.lidar.session`` in the capture's window, in the frames' local frame (None when unset)."""
    lcfg = cfg.nerf.get("lidar")
    check_lidar_settings(cfg)
    if lcfg is None or not lcfg.get("session"):
        if float(cfg.nerf.loss.get("depth", 0.0)) > 0:
            raise InputError(None, "nerf.loss.depth > 0 needs LiDAR returns: set nerf.lidar.session=DIR")
        return None
    weights = [float(cfg.nerf.loss.get(k, 0.0)) for k in ("lidar_free", "lidar_termination", "depth")]
    if not any(w > 0 for w in weights):
        log.info("nerf.lidar.session is set but every LiDAR loss weight is 0: not read")
        return None
    session = Path(lcfg.session)
    if not session.is_dir():
        raise InputError(session, "nerf.lidar.session: session folder not found")
    traj_path = Path(lcfg.trajectory) if lcfg.get("trajectory") else session / "slam_poses.csv"
    if not traj_path.is_file():
        raise InputError(traj_path, "nerf.lidar.trajectory: trajectory of the LiDAR session not found")
    t0, t1 = capture_window(frames, cfg.data.path)
    margin = int(round(float(lcfg.margin_s) * 1e9))
    scans = read_scans(session, t0 - margin, t1 + margin)
    if len(scans.t_ns) == 0:
        raise InputError(session / "individual_clouds", f"no LiDAR scan stamped in the capture's window "
                                                          f"[{t0 - margin}, {t1 + margin}] ns")
    traj = read_trajectory(traj_path)
    T, valid = interpolate_poses(traj.t_ns, traj.T, scans.t_ns)
    if not valid.any():
        raise InputError(traj_path, f"no pose for any of the {len(scans.t_ns)} scans in the window (trajectory "
                                    f"[{traj.t_ns[0]}, {traj.t_ns[-1]}] ns)")
    if not valid.all():
        log.warning("%d of %d scans lie outside %s and are skipped", int((~valid).sum()), len(valid), traj_path)
    points = [p for p, ok in zip(scans.points_base, valid, strict=True) if ok]
    rays = scan_rays(points, T[valid], scans.T_base_lidar, frames.offset)
    log.info("LiDAR: %d scans, %d beams from %s", len(points), len(rays), session)
    return rays


def rewrite_data_override(argv: list[str]) -> list[str]:
    """``data=PATH`` → ``data.path=PATH`` (``data`` is also the node of ``data.downscale`` etc.)."""
    return [f"data.path={a[len('data='):]}" if a.startswith("data=") else a for a in argv]


def _app():
    from sapling_jax.pipeline.app import stage_app

    @stage_app("train")
    def run(cfg: DictConfig, out: Path) -> None:
        enable_compile_cache(cfg.train.get("compile_cache"), float(cfg.train.get("compile_cache_min_seconds", 0.0)))
        frames = load_frames(cfg.data.path)
        if frames.aabb is None and cfg.data.aabb is None:  # one box for the train and the test views
            frames.aabb = scene_box(frames, float(cfg.data.box_scale))
        frames_train, frames_test = split_frames(frames, int(cfg.data.holdout_every))
        coupling = load_coupling(cfg, frames)
        lidar = load_lidar(cfg, frames)
        depths = None
        if lidar is not None and float(cfg.nerf.loss.depth) > 0:
            box = frames.aabb if cfg.data.aabb is None else np.asarray(cfg.data.aabb, np.float64)
            depths = lidar_depth_maps(lidar, scaled_frames(frames_train, int(cfg.data.downscale)), box)
        if coupling is not None:  # the run's config.yaml points eval/export at the coupled poses
            cfg = cfg.copy()
            OmegaConf.set_struct(cfg, False)
            cfg.data.input_path, cfg.data.path = str(cfg.data.path), str(out / "transforms.json")
        try:
            res = train(frames_train, cfg, out, coupling=coupling, frames_val=frames_test if len(frames_test) else None,
                        depths=depths, lidar=lidar)
        except TrainingDiverged as err:
            print(f"sapling-jax train: error: {err}", file=sys.stderr)
            sys.exit(3)
        if coupling is not None:
            write_coupling(out, coupling, res.pose_params, frames, frames_train)
        print(f"trained {res.steps} steps in {res.seconds:.1f} s ({res.samples_per_second / 1e6:.3f} M samples/s), "
              f"batch PSNR {res.final_psnr:.2f} dB -> {out}")

    return run


def main() -> None:
    sys.argv = [sys.argv[0], *rewrite_data_override(sys.argv[1:])]
    _app()()


if __name__ == "__main__":
    main()
