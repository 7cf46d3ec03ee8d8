"""The coupling of a posed capture (what ``sapling-jax train coupling=joint`` trains on), on :class:`Frames`.

The sfm stage writes the images' loose poses ``N(S_U·z_k)`` (``transforms.json``, map frame M) and
their SLAM camera poses ``y_k`` (``transforms_slam.json``). Since ``N(S·N(S_U·z)) = N((S·S_U)·z)``,
the loose poses themselves serve as the SfM poses ``z_k`` in a metric frame ``F = M`` with ``S0 = I``:
the learned ``S`` is then the correction of the Umeyama alignment, ``S·S_U`` the joint ``T_M_F``.

After training, every frame gets its coupled pose (:func:`coupled_frames`): training frames
``P_k = N(S·z_k)·exp(δ_k)``, held-out frames ``N(S·z_k)`` (no δ: they were not seen), or the SLAM pose in
``slam_only`` mode. Written as the run's ``transforms.json``, they are the poses eval and export use.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sapling_jax.io.frames import Frames

from .evaluate import rotation_angle_deg
from .joint import CouplingConfig, JointCoupling
from .sim3_param import sim3_split


def absolute_poses(frames: Frames) -> np.ndarray:
    """``T_frame_cam`` with the re-centring offset added back, (N, 4, 4)."""
    T = np.asarray(frames.T_frame_cam, np.float64).copy()
    T[:, :3, 3] += frames.offset
    return T


def match_poses(frames: Frames, other: Frames) -> tuple[np.ndarray, list[str]]:
    """``other``'s absolute poses in ``frames``' order, matched by resolved image path, else by unique file
    name; ``(T (N, 4, 4), missing image names)`` with NaN rows where no pose matches."""
    T_other = absolute_poses(other)
    by_path = {Path(p).resolve(): i for i, p in enumerate(other.image_paths)}
    names = [Path(p).name for p in other.image_paths]
    by_name = {n: i for i, n in enumerate(names) if names.count(n) == 1}
    out = np.full((len(frames), 4, 4), np.nan)
    missing = []
    for k, p in enumerate(frames.image_paths):
        i = by_path.get(Path(p).resolve(), by_name.get(Path(p).name))
        if i is None:
            missing.append(Path(p).name)
        else:
            out[k] = T_other[i]
    return out, missing


def joint_from_frames(cfg: CouplingConfig, frames: Frames, T_M_cam_slam: np.ndarray,
                      slam_sigma: np.ndarray | None = None) -> JointCoupling:
    """The plug-in for ``frames`` (all of the capture, loose poses in M) and their SLAM poses ``y_k``
    (absolute, same order): ``z_k`` = the loose poses, ``S0 = I``; rows picked by image path in ``init``."""
    z = absolute_poses(frames)
    if cfg.mode == "slam_only":
        return JointCoupling(cfg, T_M_cam_slam, names=frames.image_paths, slam_sigma=slam_sigma)
    return JointCoupling(cfg, T_M_cam_slam, z, np.eye(4), names=frames.image_paths, slam_sigma=slam_sigma)


def coupled_frames(coupling: JointCoupling, params: dict, frames: Frames) -> Frames:
    """A copy of ``frames`` (the coupling's N frames) with the coupled poses: learned ``P_k`` for the
    rows the trainer was given (``coupling.rows``), ``N(S·z_k)`` / ``y_k`` for the others."""
    if coupling.cfg.mode == "slam_only":
        T = coupling.T_M_cam_slam.copy()
    else:
        T = coupling.initial_poses(coupling.T_F_cam, coupling.S_M_F_learned(params))
    T[coupling.rows] = coupling.T_M_cam(params)
    out = frames.subset(np.arange(len(frames)))
    T[:, :3, 3] -= out.offset
    out.T_frame_cam = T
    out.meta = dict(out.meta, coupling=coupling.cfg.mode)
    return out


def coupling_summary(coupling: JointCoupling, params: dict, T_in: np.ndarray) -> dict:
    """What the coupling did to the training cameras ``T_in`` (their input poses, absolute, the trainer's
    order): the learned Sim(3) correction and the camera changes, and the cameras' residual to SLAM
    before and after (centre distance in m, rotation angle in degrees)."""
    T_out = coupling.T_M_cam(params)
    y = coupling.T_M_cam_slam[coupling.rows]

    def gap(A, B) -> dict:
        d = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
        r = rotation_angle_deg(np.swapaxes(A[:, :3, :3], 1, 2) @ B[:, :3, :3])
        return {"centre_mean_m": float(d.mean()), "centre_max_m": float(d.max()), "rot_mean_deg": float(r.mean()),
                "rot_max_deg": float(r.max())}

    out = {"mode": coupling.cfg.mode, "n_train": len(T_out), "camera_change": gap(T_out, T_in),
           "slam_residual_before": gap(T_in, y), "slam_residual_after": gap(T_out, y),
           "delta_norm_mean": {"t_m": float(np.linalg.norm(np.asarray(params["delta"])[:, :3], axis=1).mean()),
                               "r_deg": float(np.rad2deg(np.linalg.norm(np.asarray(params["delta"])[:, 3:],
                                                                        axis=1).mean()))}}
    if coupling.cfg.mode != "slam_only":
        S = coupling.S_M_F_learned(params)
        dS = S @ np.linalg.inv(coupling.S_M_F)
        s, R, _ = sim3_split(dS)
        c = T_in[:, :3, 3].mean(axis=0)  # (S's translation alone is about the far map origin)
        out["sim3_correction"] = {"S": dS, "scale": s, "rot_deg": float(rotation_angle_deg(R)),
                                  "centroid_shift_m": float(np.linalg.norm(dS[:3, :3] @ c + dS[:3, 3] - c))}
    return out
