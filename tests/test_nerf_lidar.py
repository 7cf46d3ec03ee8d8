"""LiDAR line-of-sight supervision (nerf/lidar.py) against analytic truth: beams through a box with known empty
space and a known surface; scans of an analytic sphere + ground read from a hand-built session in ``M1``."""

from __future__ import annotations

import logging
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from hydra import compose, initialize_config_dir

from sapling_jax.io import CameraModel, Frames, InputError, RigCalibration, Trajectory, write_image
from sapling_jax.io.calibration import write_calibration
from sapling_jax.io.cloud import Cloud
from sapling_jax.io.cloud_files import write_cloud
from sapling_jax.io.session import scan_file_name
from sapling_jax.io.trajectory import write_trajectory
from sapling_jax.nerf.field import RadianceField, init_field
from sapling_jax.nerf.lidar import LidarRays, epsilon, lidar_device_data, lidar_losses, line_of_sight, rays_in_box
from sapling_jax.nerf.occupancy import init_grid
from sapling_jax.nerf.renderer import RenderSpec
from sapling_jax.nerf.scene import scene_setup
from sapling_jax.nerf.train import lidar_data, train

REPO = Path(__file__).resolve().parents[1]
BOX = ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
SPEC = RenderSpec(BOX, BOX, n_steps=256, budget=4096)
EPS = 0.05


def beam(t_hit: float) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One beam from (−3, 0, 0) along +x: it enters the box at t = 2 and leaves at t = 4."""
    return jnp.array([[-3.0, 0.0, 0.0]]), jnp.array([[1.0, 0.0, 0.0]]), jnp.array([t_hit])


def slab(lo: float, hi: float, sigma: float):
    """Density ``sigma`` where ``lo ≤ x < hi`` (world x; x01 = (x + 1)/2), 0 elsewhere."""
    return lambda x01: jnp.where((2 * x01[:, 0] - 1 >= lo) & (2 * x01[:, 0] - 1 < hi), sigma, 0.0)


def los(density, t_hit: float) -> dict:
    o, d, t = beam(t_hit)
    return {k: np.asarray(v) for k, v in line_of_sight(density, o, d, t, jnp.float32(EPS), init_grid(8), SPEC,
                                                        SPEC.budget).items()}


def test_no_density_in_front_of_the_return_is_no_free_space_loss():
    # surface at x = 0.5 (t_hit = 3.5): density only from 1 cm before it, inside ε
    out = los(slab(0.49, 1.0, 200.0), 3.5)
    assert abs(out["free"][0]) < 1e-6
    assert out["inside"][0] and out["complete"][0]
    assert out["near"][0] > 0.9  # the ray terminates within ±ε of the return


def test_fog_in_front_of_the_return_is_its_opacity():
    # fog σ = 2 /m over x ∈ [−0.5, 0): the free-space loss is the fog's opacity 1 − exp(−σ L), L = 0.5 m
    out = los(slab(-0.5, 0.0, 2.0), 3.5)
    assert out["free"][0] == pytest.approx(1 - np.exp(-1.0), abs=0.02)
    assert out["near"][0] < 1e-6  # nothing at the return


def test_return_beyond_the_box_makes_the_whole_chord_free_space():
    out = los(slab(-2.0, 2.0, 1.0), 10.0)  # uniform σ = 1 over the 2 m chord, the return far behind the box
    assert out["free"][0] == pytest.approx(1 - np.exp(-2.0), abs=0.02)
    assert not out["inside"][0]


def test_epsilon_combines_range_noise_and_cell():
    assert epsilon(0.01, 3.0, 0.04) == pytest.approx(0.05)


def test_rays_in_box_keeps_beams_that_cross_it_before_their_return():
    o = np.array([[-3.0, 0, 0], [-3.0, 0, 0], [-3.0, 5.0, 0]])
    d = np.array([[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    kept = rays_in_box(LidarRays(o, d, np.array([3.0, 1.5, 10.0])), np.array(BOX))
    assert len(kept) == 1 and kept.t_hit[0] == 3.0  # the second returns before the box, the third misses it


def tiny_cfg(out: Path, *overrides: str):
    from tests.test_nerf_train import TINY

    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        return compose("train", overrides=[*TINY, f"out={out}", *overrides])


def test_free_space_gradient_removes_density_in_front_of_the_returns(tmp_path):
    """A fresh field (positive density everywhere) trained on the free-space loss alone: the loss and the density
    along the beams before their returns (surface at x = 0.3) fall."""
    cfg = tiny_cfg(tmp_path, "nerf.model.density_bias=1.0")
    box = np.array(BOX) * 0.5
    scene = scene_setup(cfg.nerf, box, 1)
    model, params = init_field(jax.random.PRNGKey(0), scene.field)
    rng = np.random.default_rng(0)
    yz = rng.uniform(-0.4, 0.4, (256, 2))
    o = np.c_[np.full(256, -2.0), yz]
    rays = LidarRays(o, np.tile([1.0, 0, 0], (256, 1)), np.full(256, 2.3))
    data = lidar_device_data(rays, 0.03, 256)
    spec, grid = scene.render, init_grid(16)

    def loss(p, key):
        dens = lambda x: model.apply(p, x, method=RadianceField.density)  # noqa: E731
        return lidar_losses(dens, data, grid, spec, 128, 16384, key)["loss_lidar_free"]

    def mean_sigma(p, x_lo, x_hi):
        x = np.c_[np.linspace(x_lo, x_hi, 64).repeat(16), np.tile(yz[:16], (64, 1))]
        x01 = (x - scene.grid_box[0]) / (scene.grid_box[1] - scene.grid_box[0])
        return float(jnp.mean(model.apply(p, jnp.asarray(x01, jnp.float32), method=RadianceField.density)))

    front0 = mean_sigma(params, -0.45, 0.2)
    tx = optax.adam(1e-2)
    state = tx.init(params)
    grad = jax.jit(jax.value_and_grad(loss))
    l0 = None
    for k in range(40):
        value, g = grad(params, jax.random.PRNGKey(k))
        l0 = float(value) if l0 is None else l0
        upd, state = tx.update(g, state, params)
        params = optax.apply_updates(params, upd)
    assert l0 > 0.5 and float(value) < 0.2 * l0
    assert mean_sigma(params, -0.45, 0.2) < 0.2 * front0


# --- a hand-built session: scans of an analytic sphere (r = 0.3 about c) over the ground z = c_z − 0.5 -----------
OFFSET = np.array([500000.0, 5700000.0, 100.0])
CENTRE = OFFSET + np.array([0.0, 0.0, 0.0])
R_SPHERE, SIGMA = 0.3, 0.01
T0 = 1_784_000_000_000_000_000
T_BASE_LIDAR = np.eye(4)
T_BASE_LIDAR[:3, 3] = [0.05, 0.0, 0.12]


def cast(o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Range to the first hit of the sphere or the ground plane (inf when none)."""
    oc = o - CENTRE
    b = d @ oc
    disc = b * b - (oc @ oc - R_SPHERE**2)
    t_s = np.where(disc > 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    t_s = np.where(t_s > 0, t_s, np.inf)
    ground = CENTRE[2] - 0.5
    t_g = np.where(d[:, 2] < -1e-6, (ground - o[2]) / np.minimum(d[:, 2], -1e-6), np.inf)
    return np.minimum(t_s, t_g)


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> tuple[Path, Path, Frames]:
    """``sessions/s/{individual_clouds,calibration.yaml}`` + a trajectory ``T_M1_base`` at 2 Hz over 10 s, a scan
    every 1 s from 1.5 m around the sphere; frames (dome window 3–7 s) with the transforms' offset and box."""
    root = tmp_path_factory.mktemp("lidar_session")
    ses = root / "sessions" / "s"
    rng = np.random.default_rng(1)
    t_ns = T0 + np.arange(21, dtype=np.int64) * 500_000_000
    T = np.repeat(np.eye(4)[None], len(t_ns), 0)
    for i in range(len(t_ns)):
        a = 0.3 * i
        T[i, :3, :3] = rot_z(a + np.pi)  # base x faces the sphere
        T[i, :3, 3] = CENTRE + [1.5 * np.cos(a), 1.5 * np.sin(a), -0.1]
    traj_path = write_trajectory(root / "merged.csv", Trajectory(t_ns, T, frame="M1"), "vilens")
    el, az = np.meshgrid(np.deg2rad(np.linspace(-40, 20, 24)), np.deg2rad(np.linspace(-60, 60, 60)), indexing="ij")
    d_l = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
    for i in range(0, len(t_ns), 2):
        T_M_l = T[i] @ T_BASE_LIDAR
        d = d_l @ T_M_l[:3, :3].T
        r = cast(T_M_l[:3, 3], d)
        ok = np.isfinite(r)
        p_l = d_l[ok] * (r[ok] + rng.normal(0, SIGMA, ok.sum()))[:, None]
        write_cloud(ses / "individual_clouds" / scan_file_name(int(t_ns[i])),
                    Cloud(p_l @ T_BASE_LIDAR[:3, :3].T + T_BASE_LIDAR[:3, 3]))
    cam = CameraModel(16, 16, 18.0, 18.0, 8.0, 8.0)
    write_calibration(ses / "calibration.yaml", RigCalibration({"cam0": cam}, {"cam0": np.eye(4)},
                                                               {"T_base_lidar": T_BASE_LIDAR}))
    frames = Frames([root / f"{i}.png" for i in range(3)], [cam] * 3, np.repeat(np.eye(4)[None], 3, 0),
                    t_ns=T0 + np.array([3, 5, 7]) * 1_000_000_000, offset=OFFSET, frame="M1",
                    aabb=np.array([[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]]),
                    meta={"t_start_ns": T0 + 3_000_000_000, "t_end_ns": T0 + 7_000_000_000})
    return ses, traj_path, frames


def lidar_cfg(tmp_path: Path, ses: Path, traj: Path, *extra: str):
    return tiny_cfg(tmp_path, f"nerf.lidar.session={ses}", f"nerf.lidar.trajectory={traj}",
                    "nerf.lidar.margin_s=0.5", "nerf.loss.lidar_free=0.1", *extra)


def test_session_beams_hit_the_true_surface_in_m1(session, tmp_path):
    from experiments.train import load_lidar

    ses, traj, frames = session
    rays = load_lidar(lidar_cfg(tmp_path, ses, traj), frames)
    # scans at 2.5..7.5 s (window 3–7 s ± 0.5 s): 3, 4, ..., 7 s, i.e. poses 6, 8, .., 14
    assert len(rays) > 1000
    p = rays.returns + OFFSET
    on_sphere = np.abs(np.linalg.norm(p - CENTRE, axis=1) - R_SPHERE)
    on_ground = np.abs(p[:, 2] - (CENTRE[2] - 0.5))
    residual = np.minimum(on_sphere, on_ground)
    assert np.percentile(residual, 99) < 4 * SIGMA  # within the range noise
    assert np.std(residual[on_sphere < on_ground]) < 1.5 * SIGMA
    T = np.loadtxt(traj, delimiter=",", comments="#")
    sensors = np.unique(np.round(rays.origins + OFFSET, 6), axis=0)
    assert len(sensors) == 5  # one origin per scan in the window: T_M1_base · t_base_lidar
    for k, i in enumerate(range(6, 15, 2)):
        a = 0.3 * i
        truth = CENTRE + [1.5 * np.cos(a), 1.5 * np.sin(a), -0.1] + rot_z(a + np.pi) @ T_BASE_LIDAR[:3, 3]
        assert np.min(np.linalg.norm(sensors - truth, axis=1)) < 1e-6, (k, T.shape)
    assert np.allclose(np.linalg.norm(rays.dirs, axis=1), 1.0)


def test_missing_or_empty_lidar_input_is_one_input_error(session, tmp_path):
    from experiments.train import load_lidar

    ses, traj, frames = session
    with pytest.raises(InputError, match="session folder not found"):
        load_lidar(lidar_cfg(tmp_path, ses.parent / "nope", traj), frames)
    with pytest.raises(InputError, match="trajectory"):
        load_lidar(lidar_cfg(tmp_path, ses, traj.parent / "none.csv"), frames)
    late = frames.subset(np.arange(3))
    late.meta = {"t_start_ns": T0 + 60_000_000_000, "t_end_ns": T0 + 70_000_000_000}
    with pytest.raises(InputError, match="no LiDAR scan stamped in the capture's window"):
        load_lidar(lidar_cfg(tmp_path, ses, traj), late)
    with pytest.raises(InputError, match="nerf.lidar.session"):
        load_lidar(tiny_cfg(tmp_path, "nerf.loss.depth=0.1"), frames)
    assert load_lidar(tiny_cfg(tmp_path), frames) is None  # no LiDAR asked for: the LLFF / real-data case
    # settings that would silently do nothing (a negative weight) or cannot run (an empty batch) are refused
    with pytest.raises(InputError, match="nerf.loss.lidar_free must be >= 0"):
        load_lidar(lidar_cfg(tmp_path, ses, traj, "nerf.loss.lidar_free=-0.1"), frames)
    with pytest.raises(InputError, match="nerf.lidar.batch must be >= 1"):
        load_lidar(lidar_cfg(tmp_path, ses, traj, "nerf.lidar.batch=0"), frames)


def sphere_images(frames: Frames, root: Path) -> Frames:
    """Views of the sphere (grey) from 1.6 m for the train test, stamped inside the window."""
    from tests.conftest import look_at

    cam = CameraModel(24, 24, 26.0, 26.0, 12.0, 12.0)
    poses, paths = [], []
    for i in range(8):
        a = 2 * np.pi * i / 8
        T = look_at(1.6 * np.array([np.cos(a), np.sin(a), 0.3]))
        d = (np.stack(np.meshgrid(np.arange(24) + 0.5, np.arange(24) + 0.5), -1).reshape(-1, 2) - 12.0) / 26.0
        d = np.c_[d, np.ones(len(d))] @ T[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        hit = np.isfinite(cast(T[:3, 3] + OFFSET, d))
        paths.append(root / f"{i}.png")
        write_image(paths[-1], np.where(hit[:, None], 0.4, 1.0).reshape(24, 24, 1).repeat(3, -1).astype(np.float32))
        poses.append(T)
    return Frames(paths, [cam] * 8, np.stack(poses), t_ns=np.full(8, T0 + 4_000_000_000), offset=OFFSET, frame="M1",
                  aabb=frames.aabb, meta=frames.meta)


def test_training_with_lidar_runs_and_no_beam_in_the_box_trains_without(session, tmp_path, caplog):
    from experiments.train import load_lidar

    ses, traj, frames = session
    views = sphere_images(frames, tmp_path)
    cfg = lidar_cfg(tmp_path, ses, traj, "nerf.loss.lidar_termination=0.01", "train.max_steps=6", "train.log_every=1")
    rays = load_lidar(cfg, views)
    res = train(views, cfg, tmp_path / "run", lidar=rays)
    last = res.history[-1]
    assert np.isfinite(last["loss_lidar_free"]) and 0 <= last["loss_lidar_free"] <= 1
    assert 0 <= last["loss_lidar_termination"] <= 1 and last["n_lidar_complete"] > 0
    import json

    summary = json.loads((tmp_path / "run" / "train.json").read_text())
    assert summary["lidar_rays_in_box"] == len(rays_in_box(rays, np.asarray(res.scene.render.aabb)))
    assert 0 < summary["lidar_rays_in_box"] < len(rays)
    away = LidarRays(rays.origins + [0.0, 0.0, 50.0], rays.dirs, rays.t_hit)  # 50 m above the box
    data: dict = {}
    with caplog.at_level(logging.WARNING, logger="sapling_jax.nerf"):
        info = lidar_data(away, res.scene, cfg.nerf, data)
    assert "no LiDAR rays in the box" in caplog.text
    assert info["lidar_rays_in_box"] == 0 and "lidar_o" not in data  # the step then has no LiDAR term
