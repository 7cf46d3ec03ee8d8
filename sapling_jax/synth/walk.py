"""The handheld device walk: a lawnmower pattern over the plot with an inward-facing dome at each sapling.

The operator walks the rows (parallel to x) at ``walk_speed``; level with a sapling they step to it,
walk ``len(dome_radii)`` rings around it at increasing heights facing its stem, and step back. Each ring
is aimed (and, if need be, widened) so the whole sapling, stem base to crown top, is in the front camera's
vertical field (:func:`dome_pitch`, :func:`fit_radius`). The base frame is x forward, y left, z up; the device
is held ``hold_height_m`` above the ground, tilted slightly down while walking, with a walking bob and smooth
hand shake. Poses ``T_W_base`` are sampled at ``rate_hz``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sapling_jax.geometry import so3_exp

from .plot import Plot, ground_z


@dataclass
class Walk:
    """True device trajectory and the dome windows (``domes[k] = (sapling index, t_start_ns, t_end_ns)``)."""

    t_ns: np.ndarray
    T_W_base: np.ndarray
    in_dome: np.ndarray  # (N,) sapling index of the dome a pose belongs to, -1 while walking
    domes: list[tuple[int, int, int]]


@dataclass
class _Leg:
    xy: np.ndarray  # (K, 2) dense path
    height: np.ndarray  # (K,) above the ground
    speed: float
    pitch: np.ndarray  # (K,) view elevation ψ, radians (up positive)
    face: np.ndarray | None  # (2,) xy the device faces (a sapling's stem), or None: along the path
    dome: int = -1


@dataclass(frozen=True)
class _Aim:
    """What a dome ring must frame, in the sapling's base frame (heights above its stem base, metres)."""

    top: float  # crown top plus margin, z_t = (1 + top_margin)·H
    crown: float  # horizontal half-width ρ of the crown near its top
    half: float  # α: half the vertical angle the sapling must fit in, radians
    ahead: float  # the front camera's centre ahead of the device base


def sapling_elevations(d, z_cam, z_top, crown) -> tuple[np.ndarray, np.ndarray]:
    """Elevations ``(ε_b, ε_t)`` of the stem base and the crown top seen from a camera ``d`` metres from the stem,
    ``z_cam`` above its base: ``ε_b = atan2(−z_c, d)``; the top is a disc of radius ρ at ``z_t``, so its highest
    point in view is its near edge ``ε_t = atan2(z_t − z_c, d − ρ)`` (its far edge, ``d + ρ``, when looked down on)."""
    d, z_cam = np.asarray(d, np.float64), np.asarray(z_cam, np.float64)
    near = np.where(z_top > z_cam, d - crown, d + crown)
    return np.arctan2(-z_cam, d), np.arctan2(z_top - z_cam, np.maximum(near, 0.05 * d))


def dome_pitch(d, z_cam, aim: _Aim) -> np.ndarray:
    """Pitch ψ that centres ``[ε_b, ε_t]`` in the view, ``ψ = (ε_b + ε_t)/2``; where the extent is wider than
    ``2α`` the top stays in frame, ``ψ = ε_t − α`` (the base leaves it first)."""
    eps_b, eps_t = sapling_elevations(d, z_cam, aim.top, aim.crown)
    return np.where(eps_t - eps_b <= 2 * aim.half, 0.5 * (eps_b + eps_t), eps_t - aim.half)


def fit_radius(r: float, z_cam: float, aim: _Aim) -> float:
    """The smallest ring radius ``≥ r`` from which the sapling's extent ``ε_t − ε_b`` fits ``2α`` (the operator
    steps back until the plant is in frame); the extent shrinks with distance, so bisect."""

    def fits(radius: float) -> bool:
        eps_b, eps_t = sapling_elevations(radius - aim.ahead, z_cam, aim.top, aim.crown)
        return bool(eps_t - eps_b <= 2 * aim.half)

    if fits(r):
        return float(r)
    lo, hi = r, r + 1.0
    while not fits(hi):
        lo, hi = hi, hi + 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return float(hi)


def _line(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
    return a + np.linspace(0, 1, n)[:, None] * (b - a)


def _dome_legs(
    plot: Plot, k: int, entry: np.ndarray, radii, heights, aim: _Aim, cfg: dict, hold: float
) -> list[_Leg]:
    c = plot.sapling_xy[k]
    z_base = float(ground_z(plot.terrain, c))
    walk_pitch = -np.deg2rad(cfg["walk_pitch_deg"])
    theta0 = np.arctan2(entry[1] - c[1], entry[0] - c[0])
    xy, h = [], []
    for j, (r, z) in enumerate(zip(radii, heights)):
        n = max(16, int(2 * np.pi * r / 0.02))
        th = theta0 + 2 * np.pi * np.arange(n) / n
        r_next = radii[j + 1] if j + 1 < len(radii) else r
        z_next = heights[j + 1] if j + 1 < len(heights) else z
        ramp = np.clip((np.arange(n) / n - 0.85) / 0.15, 0, 1)  # move to the next ring over the last 15 %
        xy.append(c + (r + ramp * (r_next - r))[:, None] * np.stack([np.cos(th), np.sin(th)], 1))
        h.append(z + ramp * (z_next - z))
    xy, h = np.concatenate(xy), np.concatenate(h)
    # the camera's height above the stem base follows the terrain under the operator
    z_cam = h + ground_z(plot.terrain, xy) - z_base
    pitch = dome_pitch(np.linalg.norm(xy - c, axis=1) - aim.ahead, z_cam, aim)
    # stepping in and out the operator faces the stem and tilts the view between the walking pitch and the
    # ring's, no faster than pitch_rate_deg_s: a short step (a widened ring) is walked slower
    rate = np.deg2rad(cfg["pitch_rate_deg_s"])
    legs = []
    for a, b, za, zb, pa, pb in ((entry, xy[0], hold, heights[0], walk_pitch, pitch[0]),
                                 (xy[-1], entry, heights[-1], hold, pitch[-1], walk_pitch)):
        seg = _line(a, b, 0.02)
        length = np.linalg.norm([*(b - a), zb - za])
        speed = min(cfg["walk_speed"] * 0.6, rate * length / max(abs(pb - pa), 1e-9))
        legs.append(_Leg(seg, np.linspace(za, zb, len(seg)), speed, np.linspace(pa, pb, len(seg)), c))
    return [legs[0], _Leg(xy, h, cfg["dome_speed"], pitch, c, k), legs[1]]


def plan_walk(
    plot: Plot, sapling_heights: np.ndarray, cfg: dict, t0_ns: int, rng: np.random.Generator, variant: int = 0
) -> Walk:
    """The session's walk; ``cfg`` holds rate_hz, walk_speed, dome_speed, hold_height_m, walk_pitch_deg and
    the dome: ring radii ``dome_radii_m`` (scaled by ``√max(1, H)``) and heights ``dome_heights_m`` (``h + 0.5·H``
    above the ground, never under ``dome_min_height_m``: a handheld camera is not swept along the ground), aimed to
    frame the stem base and the crown top ``(1 + dome_top_margin)·H`` (crown half-width ``dome_crown_radius·H``)
    within ``dome_view_half_deg − dome_aim_margin_deg`` of the view axis, from the front camera
    ``dome_camera_ahead_m`` ahead of the base; a ring too close for that is widened. Stepping into and out of a
    dome the view tilts at most ``pitch_rate_deg_s``. Rows span
    ``|x| ≤ plot.row_half_length``.

    ``variant`` (the session index) alternates the row order, so revisits start elsewhere; each session
    also walks its rows up to ±0.4 m off the nominal lines.
    """
    hold = float(cfg["hold_height_m"])
    half = plot.row_half_length
    rows = list(plot.rows_y)
    reverse_rows, flip = variant % 2 == 1, rng.random() < 0.5
    shift = rng.uniform(-0.4, 0.4, len(rows))
    if reverse_rows:
        rows = rows[::-1]
    sapling_row = [int(np.argmin(np.abs(plot.rows_y - xy[1]))) for xy in plot.sapling_xy]
    walk_pitch = np.full(1, -np.deg2rad(cfg["walk_pitch_deg"]))
    legs: list[_Leg] = []
    for r_i, y in enumerate(rows):
        k_row = int(np.flatnonzero(plot.rows_y == y)[0])
        y = y + shift[k_row]
        sign = -1.0 if (r_i % 2 == 1) ^ flip else 1.0
        x_a, x_b = -sign * half, sign * half
        stops = sorted(
            [k for k, r in enumerate(sapling_row) if r == k_row], key=lambda k: sign * plot.sapling_xy[k, 0]
        )
        cur = np.array([x_a, y])
        if legs:  # turn to the next row
            prev = legs[-1].xy[-1]
            turn = _line(prev, cur, 0.02)
            legs.append(_Leg(turn, np.full(len(turn), hold), cfg["walk_speed"], walk_pitch.repeat(len(turn)), None))
        for k in stops:
            entry = np.array([np.clip(plot.sapling_xy[k, 0], -half, half), y])
            seg = _line(cur, entry, 0.02)
            legs.append(_Leg(seg, np.full(len(seg), hold), cfg["walk_speed"], walk_pitch.repeat(len(seg)), None))
            hk = float(sapling_heights[k])
            aim = _Aim(
                (1 + float(cfg["dome_top_margin"])) * hk,
                float(cfg["dome_crown_radius"]) * hk,
                np.deg2rad(float(cfg["dome_view_half_deg"]) - float(cfg["dome_aim_margin_deg"])),
                float(cfg["dome_camera_ahead_m"]),
            )
            heights = [max(h + 0.5 * hk, float(cfg["dome_min_height_m"])) for h in cfg["dome_heights_m"]]
            radii = [fit_radius(r * max(1.0, hk) ** 0.5, z, aim) for r, z in zip(cfg["dome_radii_m"], heights)]
            legs += _dome_legs(plot, k, entry, radii, heights, aim, cfg, hold)
            cur = entry
        seg = _line(cur, np.array([x_b, y]), 0.02)
        legs.append(_Leg(seg, np.full(len(seg), hold), cfg["walk_speed"], walk_pitch.repeat(len(seg)), None))
    return _sample(plot, legs, cfg, t0_ns, rng)


def _sample(plot: Plot, legs: list[_Leg], cfg: dict, t0_ns: int, rng: np.random.Generator) -> Walk:
    xy = np.concatenate([leg.xy for leg in legs])
    h = np.concatenate([leg.height for leg in legs])
    speed = np.concatenate([np.full(len(leg.xy), leg.speed) for leg in legs])
    dome = np.concatenate([np.full(len(leg.xy), leg.dome) for leg in legs])
    pitch = np.concatenate([leg.pitch for leg in legs])
    face = np.concatenate(
        [np.broadcast_to(np.nan if leg.face is None else leg.face, (len(leg.xy), 2)) for leg in legs]
    )
    # path length in 3D: a height change (into or out of a dome ring) takes its time too
    ds = np.r_[0.0, np.linalg.norm(np.diff(np.c_[xy, h], axis=0), axis=1)]
    t = np.cumsum(ds / speed)
    keep = np.r_[np.diff(t) > 1e-9, True]  # of points at one instant (a leg's start) the later leg's is kept
    xy, h, dome, pitch, face, t = xy[keep], h[keep], dome[keep], pitch[keep], face[keep], t[keep]
    rate = float(cfg["rate_hz"])
    n = int(np.floor(t[-1] * rate)) + 1
    ts = np.arange(n) / rate
    x, y = np.interp(ts, t, xy[:, 0]), np.interp(ts, t, xy[:, 1])
    z = np.interp(ts, t, h) + ground_z(plot.terrain, np.stack([x, y], 1))
    psi = np.interp(ts, t, pitch)
    idx = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, len(t) - 1)
    in_dome, target = dome[idx], face[idx]
    p = np.stack([x, y, z], 1)
    # heading: along the (smoothed) path while walking, at the stem inside a dome; then tilted by ψ
    vel = np.gradient(p[:, :2], axis=0)
    look = target - p[:, :2]
    head = np.where(np.isnan(look).any(1, keepdims=True), vel, look)
    head /= np.maximum(np.linalg.norm(head, axis=1, keepdims=True), 1e-9)
    fwd = np.c_[np.cos(psi)[:, None] * head, np.sin(psi)]
    w = max(1, int(0.8 * rate))
    kernel = np.ones(w) / w
    fwd = np.stack(
        [
            np.convolve(np.pad(fwd[:, k], (w // 2, w - 1 - w // 2), mode="edge"), kernel, "valid")
            for k in range(3)
        ],
        1,
    )
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    left = np.cross([0.0, 0.0, 1.0], fwd)
    left /= np.linalg.norm(left, axis=1, keepdims=True)
    R = np.stack([fwd, left, np.cross(fwd, left)], axis=2)
    # hand shake: a few random sinusoids per axis (≈ 1–2°) and a 1.8 Hz walking bob (≈ 1.5 cm)
    shake = np.zeros((n, 3))
    for k in range(3):
        for f in rng.uniform(0.15, 1.2, 3):
            shake[:, k] += np.deg2rad(0.6) * np.sin(2 * np.pi * f * ts + rng.uniform(0, 2 * np.pi))
    R = R @ so3_exp(shake)
    walking = in_dome < 0
    p[:, 2] += np.where(walking, 0.015, 0.004) * np.sin(2 * np.pi * 1.8 * ts)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, p
    t_ns = np.int64(t0_ns) + np.round(ts * 1e9).astype(np.int64)
    domes = []
    for k in np.unique(in_dome[in_dome >= 0]):
        sel = np.flatnonzero(in_dome == k)
        domes.append((int(k), int(t_ns[sel[0]]), int(t_ns[sel[-1]])))
    return Walk(t_ns, T, in_dome, domes)
