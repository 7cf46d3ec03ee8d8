"""Training one radiance field: ``train(frames_train, cfg, out_dir, coupling=None) -> TrainResult``.

Per step ``k`` (key ``fold_in(seed, k)``, so a resumed run repeats an uninterrupted one exactly):
``R`` random pixels of all training images → poses from the pose plug-in (``FixedPoses`` by default,
inside the jitted step, so gradients reach learnable poses) → rays → static-shape marching with a fixed
sample budget → field → compositing → loss. The gradient and the Adam update are two jitted functions
(on XLA:CPU a fused grad+Adam step over a large hash table is much slower; ``train.fused_step=true``
fuses them); the update donates the state. The occupancy grid is refreshed by its own jitted function
on instant-ngp's schedule. ``R`` is adapted between steps so that the budget is just filled; it is a
traced argument over fixed ``max_rays``-sized ray arrays, so the step compiles once. The step is also the
same program for every sapling of a preset: what differs between saplings travels as traced data
(:func:`device_data`: boxes and step, the hash levels ``N_l``, the number of pixels, the pose plug-in's arrays:
fixed poses, the joint coupling's SfM/SLAM poses ``z_k, y_k``, padded to the table rows) and the shapes
are bucketed (pixels padded to a power of two, ``sampler.pad_rays``; per-image tables to a multiple of
``model.image_bucket``; padded rows are never drawn), so with the persistent compilation cache
(``train.compile_cache``) the next sapling reads the compiled step back instead of compiling it. Stops at
``train.max_steps`` or ``train.max_seconds``, whichever comes first; the seconds count from the end of
the run's first step, whose JIT compile takes from seconds to a minute depending on the machine's load.

The run directory gets ``config.yaml``, ``checkpoints/`` (atomic, every ``train.checkpoint_every``),
``tb/`` (TensorBoard: losses, PSNR, lr, occupancy fraction, samples/ray, validation renders) and
``train.json``. A non-finite loss stops training with :class:`TrainingDiverged` naming step and cause.

LiDAR beams (``lidar``, :mod:`.lidar`) add the line-of-sight losses ``nerf.loss.lidar_free`` and
``nerf.loss.lidar_termination`` on ``nerf.lidar.batch`` beams per step, marched through the same occupancy grid
(density only, ``nerf.lidar.budget`` samples); only beams that cross the marching box are kept.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from omegaconf import OmegaConf
from tqdm import tqdm

from sapling_jax.io.atomic import write_json, write_text
from sapling_jax.io.errors import InputError
from sapling_jax.io.frames import Frames

from .checkpoint import fingerprint, latest_checkpoint, restore_checkpoint, save_checkpoint
from .data import RayData, build_rays, check_frames, load_images, scaled_frames, scene_box
from .field import RadianceField, init_field, shared_field
from .lidar import LidarRays, epsilon, lidar_device_data, lidar_losses, rays_in_box
from .losses import depth_l1, masked_mean, opacity_entropy, packed_distortion, photometric
from .occupancy import OccupancyGrid, init_grid, update_grid
from .optim import ema_update, make_optimizer
from .parallel import batch_mesh, check_divisible, render_sharded, replicate
from .poses import FixedPoses, PosePlugin, field_variables
from .rays import rays_from_poses
from .render import packed_normalised_distance
from .renderer import render_camera_rays
from .scene import SceneSetup, scene_setup, shape_config

log = logging.getLogger("sapling_jax.nerf")


class TrainingDiverged(RuntimeError):
    """Training produced a non-finite loss; ``step`` and ``cause`` say where and why."""

    def __init__(self, step: int, cause: str):
        self.step, self.cause = step, cause
        super().__init__(f"training diverged at step {step}: {cause}")


@dataclass
class TrainResult:
    """A trained field: ``model``/``params`` (EMA weights when enabled), occupancy ``grid``, ``scene``
    specs, learned ``pose_params`` of the plug-in, and the run's figures."""

    model: RadianceField
    params: Any
    grid: OccupancyGrid
    scene: SceneSetup
    pose_params: Any
    coupling: Any
    steps: int
    seconds: float
    samples_per_second: float
    final_loss: float
    final_psnr: float
    run_dir: Path
    history: list[dict] = field(default_factory=list)


def padded_size(n: int, pad: bool) -> int:
    """``n`` rounded up to the next power of two (``pad``), else ``n``: the ray arrays' size bucket."""
    return 1 << max(int(n) - 1, 0).bit_length() if pad else int(n)


def device_data(rays: RayData, scene: SceneSetup | None = None, model: RadianceField | None = None,
                size: int | None = None, pose_data: Any = None) -> dict[str, Any]:
    """What the jitted step reads of one scene, all as arrays, so that another scene with the same shapes runs
    the same compiled step: the pixels ``d_cam, rgb, cam[, depth]`` zero-padded to ``size`` rows with
    ``n_pixels`` the real ones (padded rows are never drawn), the render spec (traced boxes), the field's
    scene variables (:func:`~.field.shared_field`) and the pose plug-in's ``pose_data`` (its ``device_data``:
    e.g. ``R, t`` of fixed poses padded to the appearance table's rows; data, not constants of the program)."""
    n = len(rays.rgb)
    size = n if size is None else int(size)

    def pad(a: np.ndarray, fill: float = 0.0) -> jax.Array:
        return jnp.asarray(np.concatenate([a, np.full((size - n, *a.shape[1:]), fill, a.dtype)]))

    out: dict[str, Any] = {"d_cam": pad(rays.d_cam, 1.0), "rgb": pad(rays.rgb), "cam": pad(rays.cam_idx),
                           "n_pixels": jnp.int32(n)}
    if rays.depth is not None:
        out["depth"] = pad(rays.depth)
    if scene is not None:
        out["spec"] = scene.render
    if model is not None:
        out["field"] = jax.tree_util.tree_map(jnp.asarray, shared_field(model)[1])
    if pose_data is not None:
        out["pose"] = pose_data
    return out


def _device_rays(rays: RayData) -> dict[str, jax.Array]:
    """The pixels only (the scene's spec and field constants then stay compiled into the step)."""
    return device_data(rays)


def _tree_bad_leaves(tree) -> list[str]:
    out = []
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        if not np.all(np.isfinite(np.asarray(leaf))):
            out.append(jax.tree_util.keystr(path))
    return out


def diagnose(step: int, params, grads, aux: dict) -> TrainingDiverged:
    """Why the loss at ``step`` is not finite: bad parameters, bad gradients, or the loss itself."""
    bad_p = _tree_bad_leaves(params)
    if bad_p:
        return TrainingDiverged(step, f"parameters became non-finite ({', '.join(bad_p[:3])}); lower nerf.optim.lr")
    bad_g = _tree_bad_leaves(grads) if grads is not None else []
    terms = {k: float(v) for k, v in aux.items() if np.ndim(v) == 0}
    bad_terms = [k for k, v in terms.items() if not math.isfinite(v)]
    if bad_g:
        return TrainingDiverged(step, f"non-finite gradient in {', '.join(bad_g[:3])}; loss terms {bad_terms}")
    return TrainingDiverged(step, f"non-finite loss terms {bad_terms} (values {terms})")


def make_loss_fn(model: RadianceField, scene: SceneSetup, coupling: PosePlugin, loss_cfg, n_pixels: int,
                 max_rays: int, mesh=None, lidar_cfg=None):
    """``loss_fn(params, pose_params, grid, rays, key, step, n_rays)``: ``n_rays ≤ max_rays`` is traced
    (the ray arrays always hold ``max_rays``, the rest inactive), so adapting it never recompiles.

    ``rays`` is :func:`device_data`: what it carries (``n_pixels``, ``spec``, ``field``, the plug-in's ``pose``)
    is read from it, traced, instead of from ``n_pixels``/``scene``/``coupling`` (compiled in), so one
    compiled step serves every scene of a preset with the same padded shapes.

    With a device ``mesh`` (:mod:`.parallel`) the rays are rendered ``max_rays/n`` per device; the active
    rays are the first ``n_rays/n`` of every device's share, so each device gets the same load.

    When ``rays`` carries LiDAR beams (:func:`~.lidar.lidar_device_data`) and a ``nerf.loss.lidar_*`` weight is
    positive, ``lidar_cfg.batch`` of them are drawn per step (key ``fold_in(key, 1)``: the camera rays' draws are
    those of a run without LiDAR) and their line-of-sight losses added; they run on one device."""
    n_dev = 1 if mesh is None else mesh.size
    check_divisible(max_rays, scene.render.budget, mesh)
    share = jnp.arange(max_rays) % (max_rays // n_dev)  # position of each ray in its device's share
    shared, own_scene = shared_field(model)
    n_levels = scene.field.grid.n_levels
    w_free, w_term = float(loss_cfg.get("lidar_free", 0.0)), float(loss_cfg.get("lidar_termination", 0.0))
    use_lidar = lidar_cfg is not None and (w_free > 0 or w_term > 0)
    normalised_distortion = distortion_space(loss_cfg) == "normalised"

    def loss_fn(params, pose_params, grid, rays, key, step, n_rays):
        spec = rays.get("spec", scene.render)
        k_idx, k_march, k_bg = jax.random.split(key, 3)
        idx = jax.random.randint(k_idx, (max_rays,), 0, rays.get("n_pixels", n_pixels))
        cam, target = rays["cam"][idx], rays["rgb"][idx]
        pose_data = (rays["pose"],) if "pose" in rays else ()  # the plug-in's arrays as data
        R, t = coupling.camera_poses(pose_params, cam, *pose_data)
        o, d = rays_from_poses(R, t, rays["d_cam"][idx])
        active = share < n_rays // n_dev
        bg = jax.random.uniform(k_bg, (max_rays, 3)) if spec.background == "random" else None
        fvars = {**field_variables(params, coupling, step, n_levels), **rays.get("field", own_scene)}  # + c2f
        out = render_sharded(shared, fvars, o, d, cam, grid, spec, mesh, key=k_march, background=bg, active=active)
        mask = out["ray_complete"] & active
        l_rgb = photometric(out["rgb"], target, mask, str(loss_cfg.photometric), float(loss_cfg.huber_delta))
        loss = l_rgb + coupling.loss(pose_params, step, *pose_data)
        aux = {"loss_rgb": l_rgb}
        if float(loss_cfg.distortion) > 0:  # on the normalised ray distance s, or on t (scene units)
            s, ds = (packed_normalised_distance(out["t"], out["t_near"], out["t_far"], out["segment"], spec.step)
                     if normalised_distortion else (out["t"], spec.step))
            aux["loss_distortion"] = packed_distortion(out["weights"], s, out["first"], out["segment"], ds, mask)
            loss = loss + float(loss_cfg.distortion) * aux["loss_distortion"]
        if float(loss_cfg.depth) > 0 and "depth" in rays:
            aux["loss_depth"] = depth_l1(out["depth"], rays["depth"][idx], mask)
            loss = loss + float(loss_cfg.depth) * aux["loss_depth"]
        if float(loss_cfg.opacity) > 0:
            aux["loss_opacity"] = opacity_entropy(out["acc"], mask)
            loss = loss + float(loss_cfg.opacity) * aux["loss_opacity"]
        if use_lidar and "lidar_o" in rays:
            dens = partial(shared.apply, fvars, method=RadianceField.density)
            aux.update(lidar_losses(dens, rays, grid, spec, int(lidar_cfg.batch), int(lidar_cfg.budget),
                                    jax.random.fold_in(key, 1)))
            loss = loss + w_free * aux["loss_lidar_free"] + w_term * aux["loss_lidar_termination"]
        aux.update(loss=loss, mse=masked_mean((out["rgb"] - target) ** 2, mask),
                   n_valid=out["n_valid"], n_complete=jnp.sum(mask))
        return loss, aux

    return loss_fn


def distortion_space(loss_cfg) -> str:
    """``nerf.loss.distortion_space``, ``normalised`` (the default, see :mod:`.losses`) or ``metric``; an unknown
    space or a negative ``nerf.loss.distortion`` (0 = off) is an :class:`InputError`."""
    space = str(loss_cfg.get("distortion_space", "normalised"))
    if space not in ("normalised", "metric"):
        raise InputError(None, f"nerf.loss.distortion_space must be normalised or metric, got {space!r}")
    if float(loss_cfg.distortion) < 0:
        raise InputError(None, f"nerf.loss.distortion must be >= 0 (0 = off), got {loss_cfg.distortion}")
    return space


def _adapt_rays(n_rays: int, n_valid: int, budget: int, lo: int, hi: int) -> int:
    """The number of rays (a multiple of 64) whose expected samples fill ``budget``, within ``[lo, hi]``."""
    per_ray = max(n_valid / n_rays, 1e-3)
    new = 64 * int(budget / per_ray // 64)
    return int(min(max(new, lo), hi))


def _occupancy_due(step: int, occ_cfg) -> bool:
    if step < int(occ_cfg.start_step):
        return False
    return step < int(occ_cfg.warmup_steps) or step % int(occ_cfg.update_every) == 0


#: the jitted functions of the last ``_KEEP`` presets, latest last: the next sapling reuses them without tracing them
#: again (a few, so that alternating presets, e.g. a test suite's or an ablation's, do not evict each other)
_PROGRAMS: dict[tuple, tuple] = {}
_KEEP = 4


def _program_key(model: RadianceField, scene: SceneSetup, ncfg, max_steps: int, max_rays: int, mesh,
                 coupling: PosePlugin) -> tuple | None:
    """Everything :func:`_programs` compiles in (the pose plug-in's ``program_key``; its arrays are traced);
    None for a plug-in without ``device_data`` and ``program_key`` (its arrays are constants of the program)."""
    if not (hasattr(coupling, "device_data") and hasattr(coupling, "program_key")):
        return None
    parts = {k: OmegaConf.to_container(ncfg[k], resolve=True) for k in ("loss", "optim", "occupancy")}
    if ncfg.get("lidar") is not None:  # the beam batch's shapes; the paths and eps are data
        parts["lidar"] = (int(ncfg.lidar.batch), int(ncfg.lidar.budget))
    steps = None if str(ncfg.optim.schedule) == "constant" else max_steps  # only the lr schedule reads it
    return (shared_field(model)[0], scene.render.static(), repr(parts), steps, max_rays,
            None if mesh is None else tuple(d.id for d in mesh.devices.flat), coupling.program_key())


def _programs(model, scene, coupling, ncfg, n_pixels, max_rays, mesh, tx, pose_tx, ema_decay) -> tuple:
    """The jitted ``(grad_fn, update_fn, fused_fn, occ_fn)`` of a training run."""
    loss_fn = make_loss_fn(model, scene, coupling, ncfg.loss, n_pixels, max_rays, mesh, ncfg.get("lidar"))
    grad_fn = jax.jit(jax.value_and_grad(loss_fn, argnums=(0, 1), has_aux=True))

    def apply_update(params, opt_state, pose_params, pose_opt_state, ema, grads, pose_grads):
        upd, opt_state = tx.update(grads, opt_state, params)
        params = optax.apply_updates(params, upd)
        pupd, pose_opt_state = pose_tx.update(pose_grads, pose_opt_state, pose_params)
        pose_params = optax.apply_updates(pose_params, pupd)
        if ema_decay > 0:
            ema = ema_update(ema, params, ema_decay)
        return params, opt_state, pose_params, pose_opt_state, ema

    update_fn = jax.jit(apply_update, donate_argnums=(0, 1, 2, 3, 4))

    @partial(jax.jit, donate_argnums=(0, 1, 2, 3, 4))
    def fused_fn(params, opt_state, pose_params, pose_opt_state, ema, grid, rays, key, step, n_rays):
        (_, aux), (g, pg) = jax.value_and_grad(loss_fn, argnums=(0, 1), has_aux=True)(
            params, pose_params, grid, rays, key, step, n_rays)
        return (*apply_update(params, opt_state, pose_params, pose_opt_state, ema, g, pg), aux)

    occ_cfg = ncfg.occupancy
    n_cells = min(int(occ_cfg.n_cells), int(occ_cfg.resolution) ** 3)

    shared = shared_field(model)[0]

    @jax.jit
    def occ_fn(params, grid, key, data):
        dens = partial(shared.apply, {**params, **data["field"]}, method=RadianceField.density)
        return update_grid(grid, dens, key, n_cells, data["spec"].step, float(occ_cfg.decay),
                           float(occ_cfg.threshold), all_cells=n_cells >= int(occ_cfg.resolution) ** 3)

    return grad_fn, update_fn, fused_fn, occ_fn


def train(frames_train: Frames, cfg, out_dir: str | Path, coupling: PosePlugin | None = None,
          frames_val: Frames | None = None, images: list[np.ndarray] | None = None,
          depths: list[np.ndarray] | None = None, lidar: LidarRays | None = None) -> TrainResult:
    """Train on ``frames_train`` (images read at ``1/data.downscale`` unless ``images`` are given at the
    frames' camera size) with the full app config ``cfg`` (``nerf.*``, ``data.*``, ``train.*``).

    ``depths`` (one ``(H, W)`` map per frame at the training resolution, see ``data.lidar_depth_map``)
    adds LiDAR depth supervision weighted by ``nerf.loss.depth``; ``lidar`` (beams in the frames' local
    frame) the line-of-sight losses (see the module docstring; no beam through the box: logged, trained
    without); ``coupling`` is the pose plug-in."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    check_frames(frames_train)
    ncfg, tcfg = cfg.nerf, cfg.train
    distortion_space(ncfg.loss)  # before any work
    downscale = int(cfg.data.downscale) if images is None else 1
    frames = scaled_frames(frames_train, downscale)
    if images is None:
        images = load_images(frames_train, downscale, bool(cfg.data.white_background))
    aabb = np.asarray(cfg.data.aabb, np.float64) if cfg.data.get("aabb") is not None else scene_box(
        frames, float(cfg.data.box_scale))
    rays = build_rays(frames, images, depths)
    scene = scene_setup(ncfg, aabb, len(frames))
    coupling = FixedPoses() if coupling is None else coupling
    pose_params0 = coupling.init(frames)
    pose_data = None
    if hasattr(coupling, "device_data"):  # padded to the table rows: the same step for every sapling
        pose_params0, pose_data = coupling.device_data(pose_params0, scene.field.rows)

    max_steps = int(tcfg.max_steps)
    max_seconds = math.inf if tcfg.get("max_seconds") is None else float(tcfg.max_seconds)
    tx, sched = make_optimizer(ncfg.optim, max_steps)
    pose_tx = coupling.optimizer()
    seed_key = jax.random.PRNGKey(int(tcfg.seed))
    k_init, k_steps, k_occ = jax.random.split(seed_key, 3)
    model, params = init_field(k_init, scene.field)
    ema_decay = float(ncfg.optim.ema)
    state = {"params": params, "opt_state": tx.init(params), "pose_params": pose_params0,
             "pose_opt_state": pose_tx.init(pose_params0), "ema": params if ema_decay > 0 else {},
             "grid": init_grid(int(ncfg.occupancy.resolution)), "step": 0, "n_rays": int(ncfg.sampler.n_rays)}
    fp = fingerprint(shape_config(cfg))
    write_text(out_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    if bool(cfg.get("resume", False)):
        info = latest_checkpoint(out_dir)
        if info is not None:
            state = restore_checkpoint(info, state, fp)
            log.info("resumed %s at step %d", info["path"], int(state["step"]))

    mesh = batch_mesh()  # None on one device
    if mesh is not None:
        log.info("data parallel: the ray batch is split over %d devices", mesh.size)
        for k in ("params", "opt_state", "pose_params", "pose_opt_state", "ema", "grid"):
            state[k] = replicate(state[k], mesh)
    size = padded_size(len(rays.rgb), bool(ncfg.sampler.get("pad_rays", False)))
    data = device_data(rays, scene, model, size, pose_data)
    lidar_info = {}
    if lidar is not None and ncfg.get("lidar") is not None:
        lidar_info = lidar_data(lidar, scene, ncfg, data)
    rays_dev = replicate(data, mesh)
    lo, hi = int(ncfg.sampler.min_rays), int(ncfg.sampler.max_rays)
    max_rays = hi if bool(ncfg.sampler.adapt_rays) else int(ncfg.sampler.n_rays)
    prog_key = _program_key(model, scene, ncfg, max_steps, max_rays, mesh, coupling)
    programs = _PROGRAMS.pop(prog_key, None) if prog_key is not None else None
    if programs is None:
        programs = _programs(model, scene, coupling, ncfg, len(rays.rgb), max_rays, mesh, tx, pose_tx, ema_decay)
    if prog_key is not None:
        _PROGRAMS[prog_key] = programs  # the latest last
        while len(_PROGRAMS) > _KEEP:
            del _PROGRAMS[next(iter(_PROGRAMS))]
    grad_fn, update_fn, fused_fn, occ_fn = programs
    occ_cfg = ncfg.occupancy
    occ_data = {k: rays_dev[k] for k in ("spec", "field")}

    writer = _tb_writer(out_dir / "tb") if bool(tcfg.tensorboard) else None
    fused = bool(tcfg.fused_step)
    budget = scene.render.budget
    history: list[dict] = []
    step0 = int(state["step"])
    step, n_rays = step0, min(int(state["n_rays"]), max_rays)
    p, o, pp, po, ema, grid = (state[k] for k in ("params", "opt_state", "pose_params", "pose_opt_state",
                                                   "ema", "grid"))
    total_samples, last = 0, {}
    meta = {"fingerprint": fp, "config": shape_config(cfg)}
    t0, c0 = time.perf_counter(), time.process_time()  # wall and this process's CPU time (all threads)
    bar = tqdm(total=max_steps, initial=step, desc="train", unit="step", disable=not bool(tcfg.progress),
               mininterval=1.0)
    t_budget = math.inf  # max_seconds starts after the first step (its compile would eat a loaded machine's budget)
    while step < max_steps and time.perf_counter() - t_budget < max_seconds:
        if _occupancy_due(step, occ_cfg):
            grid = occ_fn(p, grid, jax.random.fold_in(k_occ, step), occ_data)
        key = jax.random.fold_in(k_steps, step)
        if fused:
            p, o, pp, po, ema, aux = fused_fn(p, o, pp, po, ema, grid, rays_dev, key, step, n_rays)
            aux = jax.device_get(aux)
            if not math.isfinite(float(aux["loss"])):
                raise diagnose(step, p, None, aux)
        else:
            (_, aux), (g, pg) = grad_fn(p, pp, grid, rays_dev, key, step, n_rays)
            aux = jax.device_get(aux)
            if not math.isfinite(float(aux["loss"])):
                raise diagnose(step, p, g, aux)
            p, o, pp, po, ema = update_fn(p, o, pp, po, ema, g, pg)
        step += 1
        if t_budget == math.inf:
            t_budget = time.perf_counter()
        n_valid = int(aux["n_valid"])
        total_samples += min(n_valid, budget)
        last = {k: float(v) for k, v in aux.items()}
        last.update(step=step, n_rays=n_rays, psnr=-10.0 * math.log10(max(last["mse"], 1e-10)),
                    samples_per_ray=n_valid / n_rays, lr=float(sched(step - 1)))
        if bool(ncfg.sampler.adapt_rays):
            n_rays = _adapt_rays(n_rays, n_valid, budget, lo, hi)
        bar.update(1)
        if step % int(tcfg.log_every) == 0 or step == max_steps:
            last["occupancy_fraction"] = float(grid.fraction())
            last["seconds"] = time.perf_counter() - t0
            last["cpu_seconds"] = time.process_time() - c0
            history.append(dict(last))
            bar.set_postfix(loss=f"{last['loss']:.4f}", psnr=f"{last['psnr']:.2f}", rays=n_rays)
            if writer is not None:
                for k in ("loss", "loss_rgb", "loss_distortion", "loss_opacity", "loss_depth", "loss_lidar_free",
                          "loss_lidar_termination", "psnr", "lr", "occupancy_fraction", "samples_per_ray", "n_rays"):
                    if k in last:
                        writer.add_scalar(f"train/{k}", last[k], step)
        if writer is not None and int(tcfg.val_every) > 0 and step % int(tcfg.val_every) == 0:
            _log_val_image(writer, model, _inference_params(p, ema, ema_decay), grid, scene,
                           frames_val if frames_val is not None else frames, int(tcfg.val_downscale), step)
        if int(tcfg.checkpoint_every) > 0 and step % int(tcfg.checkpoint_every) == 0:
            save_checkpoint(out_dir, step, _state(p, o, pp, po, ema, grid, step, n_rays), meta)
    bar.close()
    seconds, cpu_seconds = time.perf_counter() - t0, time.process_time() - c0
    save_checkpoint(out_dir, step, _state(p, o, pp, po, ema, grid, step, n_rays), meta)
    if writer is not None:
        writer.close()
    sps = total_samples / seconds if seconds > 0 else 0.0
    summary = {"steps": step, "steps_this_run": step - step0, "train_seconds": seconds,
               "train_cpu_seconds": cpu_seconds,
               "samples_per_second": sps, "final_loss": last.get("loss"), "final_psnr_batch": last.get("psnr"),
               "n_rays": n_rays, "occupancy_fraction": float(grid.fraction()), "n_train_images": len(frames),
               "image_size": [frames.cameras[0].width, frames.cameras[0].height], "fingerprint": fp,
               "aabb": scene.aabb, "grid_box": scene.grid_box, "offset": frames_train.offset,
               "frame": frames_train.frame, "epsg": frames_train.epsg, "T_E_frame": frames_train.T_E_frame,
               "hash_max_resolution": scene.field.grid.max_resolution, "devices": 1 if mesh is None else mesh.size,
               **lidar_info, "history": history}
    write_json(out_dir / "train.json", summary)
    pp = coupling.trim(pp) if pose_data is not None else pp
    return TrainResult(model, _inference_params(p, ema, ema_decay), grid, scene, pp, coupling, step, seconds, sps,
                       float(last.get("loss", float("nan"))), float(last.get("psnr", float("nan"))), out_dir,
                       history)


def lidar_data(lidar: LidarRays, scene: SceneSetup, ncfg, data: dict) -> dict:
    """Adds the beams that cross the marching box to the step's device ``data`` (padded to a power of two) with
    ``ε`` from ``nerf.lidar.range_sigma/n_sigma`` and the occupancy cell; returns the figures for ``train.json``."""
    lcfg, spec = ncfg.lidar, scene.render
    kept = rays_in_box(lidar, np.asarray(spec.aabb), float(spec.near_min))
    cell = float(scene.grid_box[1, 0] - scene.grid_box[0, 0]) / int(ncfg.occupancy.resolution)
    eps = epsilon(float(lcfg.range_sigma), float(lcfg.n_sigma), cell)
    info = {"lidar_rays": len(lidar), "lidar_rays_in_box": len(kept), "lidar_eps": eps}
    if len(kept) == 0:
        log.warning("no LiDAR rays in the box (%d beams given): training without LiDAR", len(lidar))
        return info
    data.update(lidar_device_data(kept, eps, padded_size(len(kept), True)))
    log.info("LiDAR: %d of %d beams cross the box, eps %.3f m", len(kept), len(lidar), eps)
    return info


def _inference_params(params, ema, ema_decay: float):
    return ema if ema_decay > 0 else params


def _state(p, o, pp, po, ema, grid, step, n_rays) -> dict:
    return {"params": p, "opt_state": o, "pose_params": pp, "pose_opt_state": po, "ema": ema, "grid": grid,
            "step": step, "n_rays": n_rays}


def _tb_writer(path: Path):
    from tensorboardX import SummaryWriter

    return SummaryWriter(str(path))


def _log_val_image(writer, model, params, grid, scene, frames: Frames, val_downscale: int, step: int) -> None:
    from .data import downscale_camera
    from .rays import pixel_directions

    cam = downscale_camera(frames.cameras[0], max(val_downscale, 1))
    T = frames.T_frame_cam[0]
    out = render_camera_rays(model, params, T[:3, :3], T[:3, 3], pixel_directions(cam), grid,
                             scene.eval_render())
    img = np.clip(out["rgb"].reshape(cam.height, cam.width, 3), 0, 1)
    writer.add_image("val/rgb", img, step, dataformats="HWC")
    depth = out["depth"].reshape(cam.height, cam.width)
    writer.add_image("val/acc", out["acc"].reshape(cam.height, cam.width), step, dataformats="HW")
    d = (depth - depth.min()) / max(float(np.ptp(depth)), 1e-6)
    writer.add_image("val/depth", d, step, dataformats="HW")
