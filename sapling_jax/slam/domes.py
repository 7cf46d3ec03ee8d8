"""Dome sub-trajectories ``y_ij``: the stretch of session ``j`` that circles sapling ``i`` with the cameras inward.

Around a centre ``c`` (horizontal), the device's bearing ``θ(t) = atan2(y − c_y, x − c_x)`` and
distance ``d(t)`` tell a dome apart from walking past: on a dome ``θ`` sweeps (tangential speed
``d·|θ̇| > v_min``) much faster than ``d`` changes (``|ḋ| ≤ ρ·d·|θ̇|``), ``d`` stays small and an optical
axis points at ``c``; walking up to the sapling, away from it or past it is mostly radial, and a
U-turn between rows looks along the path.

With sapling positions the window is the contiguous inward-looking sweep around the nearest
approach (around the automatic centre nearest to a position too far off, by the drift, for that).
Without them, centres are found automatically: in sliding windows, the least-squares
point nearest to the optical axes of the rig camera whose axes meet best
(``argmin_c Σ ||(I − a aᵀ)(c − o)||²``, :func:`~sapling_jax.geometry.nearest_point_to_lines`); windows whose
trajectory winds around that point while looking at it seed a dome, which is then grown the same way.
A dome must wind at least ``min_winding_deg`` around its centre: anything less is not reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sapling_jax.geometry import nearest_point_to_lines
from sapling_jax.georef.checks import check_trajectory
from sapling_jax.io.cameras import RigCalibration
from sapling_jax.io.trajectory import Trajectory


@dataclass
class DomeConfig:
    """Dome detection parameters (``configs/slam/domes.yaml`` mirrors them)."""

    max_radius_m: float = 4.0
    min_tangential_speed_mps: float = 0.08
    max_radial_ratio: float = 1.5
    end_radial_ratio: float = 0.3
    max_refine_shift_m: float = 2.0
    given_search_m: float = 3.0
    min_inward_cos: float = 0.7
    min_winding_deg: float = 300.0
    smooth_s: float = 1.0
    max_gap_s: float = 1.0
    window_s: float = 12.0
    window_step_s: float = 2.0
    merge_centres_m: float = 1.5
    seed_winding_deg: float = 150.0


@dataclass
class Dome:
    """One sapling's dome in one session.

    Attributes:
        sapling_id: the sapling's id (given) or ``"auto-<n>"`` (found automatically).
        centre_M: (3,) centre in the trajectory's map frame — the point the cameras converge on during the
            dome (refined from the given sapling position or the automatic seed); centre_E: in ``E``
            when ``T_E_M`` is given.
        images: per camera, the image paths with stamps inside ``[t_start_ns, t_end_ns]``.
        winding_deg, mean_radius_m: how far and how closely the device circled the centre.
    """

    sapling_id: str
    session: str
    t_start_ns: int
    t_end_ns: int
    centre_M: np.ndarray
    centre_E: np.ndarray | None = None
    images: dict[str, list[Path]] = field(default_factory=dict)
    winding_deg: float = 0.0
    mean_radius_m: float = 0.0

    def summary(self) -> dict:
        return {"sapling_id": self.sapling_id, "session": self.session, "t_start_ns": int(self.t_start_ns),
                "t_end_ns": int(self.t_end_ns), "duration_s": (self.t_end_ns - self.t_start_ns) * 1e-9,
                "centre_M": self.centre_M, "centre_E": self.centre_E, "winding_deg": self.winding_deg,
                "mean_radius_m": self.mean_radius_m, "images": {k: [str(p) for p in v] for k, v in self.images.items()}}


def optical_axes(traj: Trajectory, calibration: RigCalibration | None) -> np.ndarray:
    """(N, C, 3) unit optical axes in the map frame: ``R_M_base R_base_cam e_z`` per camera
    (the base x axis when there is no calibration)."""
    if calibration is None or not calibration.T_base_cam:
        return traj.T[:, None, :3, 0]
    axes = np.stack([np.asarray(T)[:3, 2] for T in calibration.T_base_cam.values()])  # (C, 3) in base
    return np.einsum("nij,cj->nci", traj.T[:, :3, :3], axes)


def _smooth(x: np.ndarray, t_s: np.ndarray, width_s: float) -> np.ndarray:
    """Moving average over ``width_s`` (time-based, so uneven stamps are fine)."""
    c = np.cumsum(np.r_[0.0, x])
    lo = np.searchsorted(t_s, t_s - width_s / 2, side="left")
    hi = np.searchsorted(t_s, t_s + width_s / 2, side="right")
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)


def sweep_mask(traj: Trajectory, axes: np.ndarray, c: np.ndarray,
               cfg: DomeConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pose: is it sweeping around ``c`` while looking at it?  Also returns the unwrapped bearing (rad)
    and the radial-to-tangential speed ratio ``|ḋ| / (d·|θ̇|)``."""
    p = traj.positions
    t_s = (traj.t_ns - traj.t_ns[0]) * 1e-9
    rel = p[:, :2] - c[:2]
    d = np.linalg.norm(rel, axis=1)
    theta = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
    omega = np.gradient(theta, t_s)
    v_tan = _smooth(np.abs(omega) * d, t_s, cfg.smooth_s)
    v_rad = np.abs(_smooth(np.gradient(d, t_s), t_s, cfg.smooth_s))
    to_c = np.asarray(c, np.float64)[None, None, :2] - p[:, None, :2]
    ax = axes[..., :2]
    cos = (ax * to_c).sum(-1) / np.maximum(np.linalg.norm(ax, axis=-1) * np.linalg.norm(to_c, axis=-1), 1e-9)
    inward = _smooth(cos.max(axis=1), t_s, cfg.smooth_s) >= cfg.min_inward_cos
    circling = (v_tan >= cfg.min_tangential_speed_mps) & (v_rad <= cfg.max_radial_ratio * v_tan)
    return (d <= cfg.max_radius_m) & circling & inward, theta, v_rad / np.maximum(v_tan, 1e-9)


def _runs(mask: np.ndarray, t_ns: np.ndarray, max_gap_ns: int) -> list[tuple[int, int]]:
    """Index ranges ``[a, b]`` of the True runs, bridging False gaps up to ``max_gap_ns``."""
    idx = np.flatnonzero(mask)
    if not len(idx):
        return []
    runs, a, b = [], idx[0], idx[0]
    for i in idx[1:]:
        if t_ns[i] - t_ns[b] <= max_gap_ns:
            b = i
        else:
            runs.append((int(a), int(b)))
            a = b = i
    runs.append((int(a), int(b)))
    return runs


def dome_at(traj: Trajectory, axes: np.ndarray, c: np.ndarray, cfg: DomeConfig) -> tuple[int, int, float] | None:
    """The sweep around ``c`` with the largest winding: ``(i_start, i_end, winding_deg)``, or None if
    it winds less than ``min_winding_deg``.

    The sweep test tolerates radial motion up to ``max_radial_ratio`` (moving between rings of a dome
    is part of it), so walking up to the sapling past its side can join the run; its ends are trimmed
    back to where the motion is mostly around ``c`` (ratio ≤ ``end_radial_ratio``).
    """
    mask, theta, ratio = sweep_mask(traj, axes, c, cfg)
    best = None
    for a, b in _runs(mask, traj.t_ns, int(cfg.max_gap_s * 1e9)):
        wind = float(np.degrees(np.abs(theta[b] - theta[a])))
        if best is None or wind > best[2]:
            best = (a, b, wind)
    if best is None or best[2] < cfg.min_winding_deg:
        return None
    a, b, _ = best  # the winding test is on the whole run (a centre off by the drift wobbles the ratio)
    while a < b and ratio[a] > cfg.end_radial_ratio:
        a += 1
    while b > a and ratio[b] > cfg.end_radial_ratio:
        b -= 1
    return a, b, float(np.degrees(np.abs(theta[b] - theta[a])))


def _centre(traj: Trajectory, axes: np.ndarray, sel: np.ndarray) -> tuple[np.ndarray, float]:
    """Where the axes of the poses ``sel`` converge: the least-squares point of the rig camera whose axes
    meet best (the one looking at the sapling; a side camera of a rig looks along the walk around it),
    and the median distance of those axes from it."""
    best, best_r = None, np.inf
    for k in range(axes.shape[1]):
        o, a = traj.positions[sel], axes[sel, k]
        p = nearest_point_to_lines(o, a)
        a = a / np.linalg.norm(a, axis=-1, keepdims=True)
        v = p - o
        r = float(np.median(np.linalg.norm(v - (v * a).sum(-1, keepdims=True) * a, axis=-1)))
        if r < best_r:
            best, best_r = p, r
    return best, best_r


def auto_centres(traj: Trajectory, axes: np.ndarray, cfg: DomeConfig) -> list[np.ndarray]:
    """Candidate dome centres from sliding windows whose optical axes meet near a point they wind around;
    of the candidates closer than ``merge_centres_m`` the best-focused one (windows that straddle the walk
    up to a dome seed it off-centre)."""
    t_s = (traj.t_ns - traj.t_ns[0]) * 1e-9
    seed_cfg = DomeConfig(**{**cfg.__dict__, "min_winding_deg": 0.0})
    candidates: list[tuple[float, np.ndarray]] = []
    for t0 in np.arange(0.0, max(t_s[-1] - cfg.window_s, 0.0) + 1e-9, cfg.window_step_s):
        sel = np.flatnonzero((t_s >= t0) & (t_s <= t0 + cfg.window_s))
        if len(sel) < 5:
            continue
        c, focus = _centre(traj, axes, sel)
        if np.linalg.norm(traj.positions[sel, :2] - c[:2], axis=1).max() > cfg.max_radius_m:
            continue
        sub = traj.subset(sel)
        mask, theta, _ = sweep_mask(sub, axes[sel], c, seed_cfg)
        if mask.mean() < 0.5 or np.degrees(abs(theta[-1] - theta[0])) < cfg.seed_winding_deg:
            continue
        candidates.append((focus, c))
    centres: list[np.ndarray] = []
    for _, c in sorted(candidates, key=lambda fc: fc[0]):
        if all(np.linalg.norm(c[:2] - o[:2]) > cfg.merge_centres_m for o in centres):
            centres.append(c)
    return centres


def images_between(images: dict, t_a: int, t_b: int) -> dict[str, list[Path]]:
    """Per camera, the image paths stamped inside ``[t_a, t_b]`` (``images[cam] = (t_ns, paths)``)."""
    out = {}
    for cam, (t, paths) in (images or {}).items():
        t = np.asarray(t, np.int64)
        out[cam] = [Path(paths[i]) for i in np.flatnonzero((t >= t_a) & (t <= t_b))]
    return out


def find_domes(trajectory: Trajectory, calibration: RigCalibration | None, images: dict | None,
               sapling_positions: dict[str, np.ndarray] | None = None, cfg: DomeConfig | dict | None = None,
               T_E_M: np.ndarray | None = None, session: str = "") -> list[Dome]:
    """Domes of one session.

    Args:
        trajectory: ``T_M_base`` (session map or ``M1`` after merging).
        calibration: the rig (optical axes from ``T_base_cam``), or None (base x axis).
        images: ``{cam: (t_ns, paths)}`` as :class:`sapling_jax.io.Session` holds them, or None.
        sapling_positions: ``{id: (3,) position in the trajectory's frame}``; None → automatic centres.
        T_E_M: optional map → Earth transform for ``centre_E``.
    """
    cfg = cfg if isinstance(cfg, DomeConfig) else DomeConfig(**dict(cfg or {}))
    check_trajectory(trajectory, None, f"session {session} trajectory" if session else "trajectory")
    axes = optical_axes(trajectory, calibration)
    if sapling_positions is not None:
        # a given position is off by the session's drift (metres at the far end of a large plot before
        # merging) and the sweep test around a point that far off fails: then the automatic centre
        # nearest to it within given_search_m stands in for it
        seeds = None
        centres = {}
        for k, v in sapling_positions.items():
            c = np.asarray(v, np.float64).reshape(3)
            if dome_at(trajectory, axes, c, cfg) is None:
                seeds = auto_centres(trajectory, axes, cfg) if seeds is None else seeds
                near = [a for a in seeds if np.linalg.norm(a[:2] - c[:2]) <= cfg.given_search_m]
                c = min(near, key=lambda a: np.linalg.norm(a[:2] - c[:2])) if near else c
            centres[str(k)] = c
    else:
        centres = {f"auto-{n}": c for n, c in enumerate(auto_centres(trajectory, axes, cfg))}
    domes = []
    for sid, c in centres.items():
        found = dome_at(trajectory, axes, c, cfg)
        # Refine the centre to where the cameras converge on this dome (a given position is off by the
        # session's drift; an automatic one comes from a short window) until the window settles.
        c0 = c
        for _ in range(3):
            if found is None:
                break
            c_new = _centre(trajectory, axes, np.arange(found[0], found[1] + 1))[0]
            if np.linalg.norm(c_new[:2] - c0[:2]) > cfg.max_refine_shift_m:
                break
            again = dome_at(trajectory, axes, c_new, cfg)
            if again is None:
                break
            c, settled, found = c_new, again[:2] == found[:2], again
            if settled:
                break
        if found is None:
            continue
        a, b, wind = found
        t_a, t_b = int(trajectory.t_ns[a]), int(trajectory.t_ns[b])
        c_E = None if T_E_M is None else np.asarray(T_E_M)[:3, :3] @ c + np.asarray(T_E_M)[:3, 3]
        r = float(np.linalg.norm(trajectory.positions[a:b + 1, :2] - c[:2], axis=1).mean())
        dome = Dome(sid, session, t_a, t_b, c, c_E, images_between(images, t_a, t_b), wind, r)
        domes.append((_ray_residual(trajectory, axes, a, b, c), dome))
    if sapling_positions is None:  # several seeds may converge on one dome: keep the best-focused one
        kept: list[Dome] = []
        for _, d in sorted(domes, key=lambda x: x[0]):
            if all(min(d.t_end_ns, k.t_end_ns) - max(d.t_start_ns, k.t_start_ns) <= 0 for k in kept):
                kept.append(d)
        for n, d in enumerate(sorted(kept, key=lambda d: d.t_start_ns)):
            d.sapling_id = f"auto-{n}"
        return sorted(kept, key=lambda d: d.t_start_ns)
    return sorted((d for _, d in domes), key=lambda d: d.t_start_ns)


def _ray_residual(traj: Trajectory, axes: np.ndarray, a: int, b: int, c: np.ndarray) -> float:
    """Mean distance from ``c`` to the optical axes of the dome's poses (how well the cameras focus on it)."""
    o = traj.positions[a:b + 1, None, :]
    ax = axes[a:b + 1] / np.linalg.norm(axes[a:b + 1], axis=-1, keepdims=True)
    v = c[None, None] - o
    return float(np.linalg.norm(v - (v * ax).sum(-1, keepdims=True) * ax, axis=-1).min(axis=1).mean())
