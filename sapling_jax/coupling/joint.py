"""Joint coupling: a learnable Sim(3) ``S`` and per-frame SE(3) corrections ``δ_k``, tied to SLAM.

Camera ``k``'s pose in the map is ``P_k = N(S·z_k)·exp(δ_k)`` where ``z_k = T_F_cam_k`` is the SfM
pose, ``S = T_M_F`` the learnable similarity (:mod:`.sim3_param`, initialised by Umeyama) and
``N(·)`` drops the scale from the rotation block (``S·z_k = [s R R_k, s R t_k + t]`` becomes the rigid
``[R R_k, s R t_k + t]``). ``δ_k = (rho, phi)`` acts in the camera frame with ``rho`` in metres (the
issue's ``S·z_k·δ_k`` with δ's SfM-unit translation ``rho/s``), zero-initialised. The objective the
trainer adds to its photometric loss is

    L_pose = w_tie · mean_k ρ(‖log(P_k^{-1} y_k)‖²_Σ) + w_prior · mean_k ‖δ_k/σ_δ‖²

with ``y_k = x_k T_base_cam`` the SLAM camera poses (:mod:`.tie`). The tie fixes the gauge (a global
similarity of cameras and field leaves the photometric loss unchanged), so ``S`` is metric.

Modes (``configs/coupling/``): ``loose`` — nothing learned, poses ``S0·z_k`` (the paper's Umeyama
coupling, through the same code path); ``joint`` — ``S`` and ``δ`` learned; ``slam_only`` — no SfM
(``z_k = y_k``, ``S = I`` fixed), ``δ`` learned around the SLAM poses.

All poses live on the device in the frames' re-centred local frame (``p_local = p_M − offset``) and
the SfM frame is re-centred at its camera centroid, so rotations of ``S`` pivot about the dome.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np
import optax

from sapling_jax.geometry.lie_jax import se3_exp
from sapling_jax.io.frames import Frames

from .schedule import c2f_level_weights, pose_lr_schedule
from .sim3_param import sim3_apply_params, sim3_params_zero, sim3_split
from .tie import KERNELS, delta_prior, tie_loss

MODES = ("loose", "joint", "slam_only")


@dataclass(frozen=True)
class CouplingConfig:
    """The ``coupling.*`` config keys (see ``configs/coupling/joint.yaml`` for their meaning)."""

    mode: str = "joint"
    learn_sim3: bool = True
    learn_delta: bool = True
    tie_weight: float = 1e-3
    prior_weight: float = 1e-3
    kernel: str = "huber"
    kernel_scale: float = 2.0
    slam_sigma_t_m: float = 0.01
    slam_sigma_r_deg: float = 0.3
    delta_sigma_t_m: float = 0.0056
    delta_sigma_r_deg: float = 0.14
    lr_sim3: float = 3e-3
    lr_sim3_final: float = 1e-4
    lr_delta: float = 1e-3
    lr_delta_final: float = 1e-5
    delay_frac: float = 0.0
    c2f_start_frac: float = 0.0
    c2f_end_frac: float = 0.0
    max_steps: int = 2000

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"coupling.mode {self.mode!r}: expected one of {MODES}")
        if self.kernel not in KERNELS:
            raise ValueError(f"coupling.kernel {self.kernel!r}: expected one of {KERNELS}")
        for k in ("slam_sigma_t_m", "slam_sigma_r_deg", "delta_sigma_t_m", "delta_sigma_r_deg", "kernel_scale"):
            if not getattr(self, k) > 0:
                raise ValueError(f"coupling.{k} must be > 0, got {getattr(self, k)}")
        if not 0.0 <= self.c2f_start_frac <= 1.0 or not 0.0 <= self.c2f_end_frac <= 1.0:
            raise ValueError(f"coupling.c2f_start_frac/c2f_end_frac must be in [0, 1], got "
                             f"{self.c2f_start_frac}, {self.c2f_end_frac}")

    @classmethod
    def from_dict(cls, d: dict) -> CouplingConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown coupling keys {sorted(unknown)}; known: {sorted(names)}")
        return cls(**d)

    def as_dict(self) -> dict:
        return asdict(self)


def _sigma6(t_m: float, r_deg: float) -> np.ndarray:
    return np.array([t_m] * 3 + [np.deg2rad(r_deg)] * 3)


class JointCoupling:
    """The NeRF trainer's pose plug-in (``init``, ``camera_poses``, ``loss``, ``optimizer``).

    Args:
        cfg: :class:`CouplingConfig`.
        T_F_cam: (N, 4, 4) SfM camera poses ``z_k`` (OpenCV camera → SfM frame, any scale). Ignored
            (replaced by ``T_M_cam_slam``) in ``slam_only`` mode; may then be None.
        T_M_cam_slam: (N, 4, 4) SLAM camera poses ``y_k = x_k T_base_cam`` in the map frame.
        S_M_F: (4, 4) initial similarity SfM → map (Umeyama); identity in ``slam_only`` mode.
        names: N image paths (as in the training :class:`Frames`) so ``init`` can pick the rows of the
            frames it is given; None: the frames are these N, in this order.
        slam_sigma: optional (N, 6) per-frame SLAM standard deviations ``(t [m] ×3, r [rad] ×3)``
            (e.g. from the pose graph's information matrices); default from the config.
        dtype: device dtype of poses and parameters (float32; float64 for gradient checks under x64).
    """

    def __init__(self, cfg: CouplingConfig, T_M_cam_slam: np.ndarray, T_F_cam: np.ndarray | None = None,
                 S_M_F: np.ndarray | None = None, names: list | None = None, slam_sigma: np.ndarray | None = None,
                 dtype=jnp.float32):
        self.cfg, self.dtype = cfg, dtype
        y = np.asarray(T_M_cam_slam, np.float64).reshape(-1, 4, 4)
        if cfg.mode == "slam_only":
            z, S = y.copy(), np.eye(4)
        else:
            if T_F_cam is None or S_M_F is None:
                raise ValueError(f"coupling mode {cfg.mode!r} needs the SfM poses T_F_cam and the initial S_M_F")
            z, S = np.asarray(T_F_cam, np.float64).reshape(-1, 4, 4), np.asarray(S_M_F, np.float64)
        if len(z) != len(y):
            raise ValueError(f"{len(z)} SfM poses but {len(y)} SLAM poses")
        if not (np.isfinite(z).all() and np.isfinite(y).all() and np.isfinite(S).all()):
            raise ValueError("non-finite SfM / SLAM poses or S_M_F")
        self.T_F_cam, self.T_M_cam_slam, self.S_M_F = z, y, S
        self.s0, self.R0, self.t0 = sim3_split(S)
        self.names = None if names is None else [str(Path(p)) for p in names]
        if self.names is not None and len(self.names) != len(y):
            raise ValueError(f"{len(self.names)} names for {len(y)} poses")
        sig = _sigma6(cfg.slam_sigma_t_m, cfg.slam_sigma_r_deg) if slam_sigma is None else np.asarray(slam_sigma)
        self.slam_sigma = np.broadcast_to(sig, (len(y), 6)).astype(np.float64)
        if not (self.slam_sigma > 0).all():
            raise ValueError("SLAM standard deviations must be > 0")
        self.delta_sigma = _sigma6(cfg.delta_sigma_t_m, cfg.delta_sigma_r_deg)
        self.rows: np.ndarray | None = None
        self.offset = np.zeros(3)

    # --- plug-in protocol -------------------------------------------------------------------------
    def init(self, frames: Frames) -> dict:
        """Select this frame set's rows, move everything into its local frame; ``θ = 0``, ``δ = 0``."""
        if self.names is None:
            if len(frames) != len(self.T_M_cam_slam):
                raise ValueError(f"coupling has {len(self.T_M_cam_slam)} poses, frames have {len(frames)}")
            rows = np.arange(len(frames))
        else:
            index = {n: i for i, n in enumerate(self.names)}
            missing = [str(p) for p in frames.image_paths if str(Path(p)) not in index]
            if missing:
                raise ValueError(f"{len(missing)} frames have no SfM/SLAM pose in the coupling, e.g. {missing[0]}")
            rows = np.array([index[str(Path(p))] for p in frames.image_paths])
        self.rows, self.offset = rows, np.asarray(frames.offset, np.float64).copy()
        z, y = self.T_F_cam[rows], self.T_M_cam_slam[rows]
        self.c_F = z[:, :3, 3].mean(axis=0)
        # S·(x' + c_F) − offset = s R x' + (t + s R c_F − offset): the local S for centred SfM points x'
        t0_local = self.t0 + self.s0 * self.R0 @ self.c_F - self.offset
        self._host = {"s0": np.float64(self.s0), "R0": self.R0, "t0": t0_local, "Rz": z[:, :3, :3],
                      "tz": z[:, :3, 3] - self.c_F, "Ry": y[:, :3, :3], "ty": y[:, :3, 3] - self.offset,
                      "inv_sig": 1.0 / self.slam_sigma[rows], "inv_sig_delta": 1.0 / self.delta_sigma}
        self._data = {k: jnp.asarray(v, self.dtype) for k, v in self._host.items()}
        return {"sim3": sim3_params_zero(self.dtype), "delta": jnp.zeros((len(rows), 6), self.dtype)}

    def all_poses(self, params: dict, data: dict | None = None) -> tuple[jnp.ndarray, jnp.ndarray]:
        """``P_k`` for every frame: ``R (N, 3, 3)``, ``t (N, 3)`` in the local frame (``data``: of
        :meth:`device_data`, padded rows included; default this frame set's own arrays)."""
        d = self._data if data is None else data
        s, R, t = sim3_apply_params(params["sim3"], d["s0"], d["R0"], d["t0"])
        D = se3_exp(params["delta"])
        RRz = R @ d["Rz"]
        Rc = RRz @ D[:, :3, :3]
        tc = jnp.einsum("nij,nj->ni", RRz, D[:, :3, 3]) + s * d["tz"] @ R.T + t
        return Rc, tc

    def camera_poses(self, params: dict, cam_idx: jnp.ndarray, data: dict | None = None
                     ) -> tuple[jnp.ndarray, jnp.ndarray]:
        R, t = self.all_poses(params, data)
        return R[cam_idx], t[cam_idx]

    def loss(self, params: dict, step: Any = None, data: dict | None = None) -> jnp.ndarray:
        """``w_tie · tie + w_prior · prior`` (independent of ``step``; annealing is in the schedules); with
        ``data`` of :meth:`device_data` the means run over its real frames only."""
        cfg = self.cfg
        if cfg.mode == "loose":
            return jnp.zeros((), jnp.float32)
        d = self._data if data is None else data
        R, t = self.all_poses(params, d)
        real = d.get("real")
        tie = tie_loss(R, t, d["Ry"], d["ty"], d["inv_sig"], cfg.kernel, cfg.kernel_scale, real)
        return cfg.tie_weight * tie + cfg.prior_weight * delta_prior(params["delta"], d["inv_sig_delta"], real)

    # --- the trainer's compiled-program reuse (nerf.poses) --------------------------------------------
    def device_data(self, params: dict, rows: int) -> tuple[dict, dict]:
        """``(params', data)``: ``δ`` and the frame set's arrays padded to ``rows`` frames (identity poses,
        unit weights, ``real = 0``), so that every frame set with the same table rows and config runs one
        compiled training step; the padded ``δ`` rows get no gradient and stay 0."""
        n = len(self.rows)
        if rows < n:
            raise ValueError(f"{rows} rows for {n} frames")
        fill = {"Rz": np.eye(3), "tz": np.zeros(3), "Ry": np.eye(3), "ty": np.zeros(3), "inv_sig": np.ones(6)}
        data = {k: jnp.asarray(np.concatenate([v, np.repeat(fill[k][None], rows - n, 0)]) if k in fill else v,
                               self.dtype) for k, v in self._host.items()}
        data["real"] = jnp.asarray(np.arange(rows) < n, self.dtype)
        delta = jnp.concatenate([params["delta"], jnp.zeros((rows - n, 6), self.dtype)])
        return {"sim3": params["sim3"], "delta": delta}, data

    def trim(self, params: dict) -> dict:
        """The parameters of the real frames from padded ones (:meth:`device_data`)."""
        return {"sim3": params["sim3"], "delta": params["delta"][:len(self.rows)]}

    def program_key(self) -> tuple:
        """All the trainer's compiled step takes from this plug-in besides :meth:`device_data`."""
        return type(self).__name__, self.cfg, jnp.dtype(self.dtype).name

    def optimizer(self) -> optax.GradientTransformation:
        """Separate Adam optimisers (and schedules) for ``S`` and ``δ``; frozen parts get zero updates."""
        cfg = self.cfg
        learn_s = cfg.mode == "joint" and cfg.learn_sim3
        learn_d = cfg.mode != "loose" and cfg.learn_delta

        def adam(lr, lr_final):
            return optax.adam(pose_lr_schedule(lr, lr_final, cfg.max_steps, cfg.delay_frac))

        txs = {"sim3": adam(cfg.lr_sim3, cfg.lr_sim3_final) if learn_s else optax.set_to_zero(),
               "delta": adam(cfg.lr_delta, cfg.lr_delta_final) if learn_d else optax.set_to_zero()}
        return optax.multi_transform(txs, {"sim3": "sim3", "delta": "delta"})

    def level_weights(self, step: Any, n_levels: int) -> jnp.ndarray | None:
        """BARF coarse-to-fine weights of the hash levels while poses are learned (None: all levels on,
        always in ``loose`` mode and when ``c2f_end_frac <= c2f_start_frac``)."""
        cfg = self.cfg
        if cfg.mode == "loose" or cfg.c2f_end_frac <= cfg.c2f_start_frac:
            return None
        return c2f_level_weights(step, cfg.max_steps, n_levels, cfg.c2f_start_frac, cfg.c2f_end_frac)

    # --- results on the host ----------------------------------------------------------------------
    def T_M_cam(self, params: dict) -> np.ndarray:
        """(N, 4, 4) float64 coupled camera poses in the map frame (offset added back)."""
        R, t = (np.asarray(a, np.float64) for a in self.all_poses(params))
        T = np.tile(np.eye(4), (len(R), 1, 1))
        T[:, :3, :3], T[:, :3, 3] = R, t + self.offset
        return T

    def S_M_F_learned(self, params: dict) -> np.ndarray:
        """(4, 4) the learned ``S = T_M_F`` in the original (un-centred) SfM and map frames."""
        th = {k: np.asarray(v, np.float64) for k, v in params["sim3"].items()}
        s, R, t_local = sim3_apply_params(th, self.s0, self.R0, np.asarray(self._data["t0"], np.float64))
        s, R, t_local = float(s), np.asarray(R), np.asarray(t_local)
        S = np.eye(4)
        S[:3, :3], S[:3, 3] = s * R, t_local + self.offset - s * R @ self.c_F
        return S

    def initial_poses(self, T_F_cam: np.ndarray, S_M_F: np.ndarray | None = None) -> np.ndarray:
        """``N(S·z)`` (M, 4, 4) in the map frame for other SfM poses (test views), ``S`` default ``S0``."""
        s, R, t = sim3_split(self.S_M_F if S_M_F is None else S_M_F)
        z = np.asarray(T_F_cam, np.float64).reshape(-1, 4, 4)
        T = np.tile(np.eye(4), (len(z), 1, 1))
        T[:, :3, :3] = R @ z[:, :3, :3]
        T[:, :3, 3] = s * z[:, :3, 3] @ R.T + t
        return T
