"""The handheld device walk: a lawnmower pattern over the plot with an inward-facing dome at each sapling.

The operator walks the rows (parallel to x) at ``walk_speed``; level with a sapling they step to it,
walk ``len(dome_radii)`` rings around it at increasing heights looking at its centre, and step back.
The base frame is x forward, y left, z up; the device is held ``hold_height_m`` above the ground, tilted
slightly down, with a walking bob and smooth hand shake. Poses ``T_W_base`` are sampled at ``rate_hz``.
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
    target: np.ndarray | None  # (3,) look-at point, or None: look along the path
    dome: int = -1


def _line(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
    return a + np.linspace(0, 1, n)[:, None] * (b - a)


def _dome_legs(
    c: np.ndarray, entry: np.ndarray, centre_z: float, radii, heights, cfg, k: int, hold: float
) -> list[_Leg]:
    theta0 = np.arctan2(entry[1] - c[1], entry[0] - c[0])
    approach = c + radii[0] * np.array([np.cos(theta0), np.sin(theta0)])
    legs = [
        _Leg(
            _line(entry, approach, 0.02),
            np.linspace(hold, heights[0], len(_line(entry, approach, 0.02))),
            cfg["walk_speed"] * 0.6,
            None,
        )
    ]
    xy, h = [], []
    for j, (r, z) in enumerate(zip(radii, heights)):
        n = max(16, int(2 * np.pi * r / 0.02))
        th = theta0 + 2 * np.pi * np.arange(n) / n
        r_next = radii[j + 1] if j + 1 < len(radii) else r
        z_next = heights[j + 1] if j + 1 < len(heights) else z
        ramp = np.clip((np.arange(n) / n - 0.85) / 0.15, 0, 1)  # move to the next ring over the last 15 %
        xy.append(c + (r + ramp * (r_next - r))[:, None] * np.stack([np.cos(th), np.sin(th)], 1))
        h.append(z + ramp * (z_next - z))
    target = np.array([c[0], c[1], centre_z])
    legs.append(_Leg(np.concatenate(xy), np.concatenate(h), cfg["dome_speed"], target, k))
    back = _line(np.concatenate(xy)[-1], entry, 0.02)
    legs.append(_Leg(back, np.linspace(heights[-1], hold, len(back)), cfg["walk_speed"] * 0.6, None))
    return legs


def plan_walk(
    plot: Plot, sapling_heights: np.ndarray, cfg: dict, t0_ns: int, rng: np.random.Generator, variant: int = 0
) -> Walk:
    """The session's walk; ``cfg`` holds rate_hz, walk_speed, dome_speed, hold_height_m, dome_radii_m,
    dome_heights_m (fractions of sapling height are added: ``h + 0.5·height``, never under
    dome_min_height_m above the ground: a handheld camera is not swept along the ground); rows span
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
            legs.append(_Leg(turn, np.full(len(turn), hold), cfg["walk_speed"], None))
        for k in stops:
            entry = np.array([np.clip(plot.sapling_xy[k, 0], -half, half), y])
            seg = _line(cur, entry, 0.02)
            legs.append(_Leg(seg, np.full(len(seg), hold), cfg["walk_speed"], None))
            hk = float(sapling_heights[k])
            radii = [r * max(1.0, hk) ** 0.5 for r in cfg["dome_radii_m"]]
            heights = [max(h + 0.5 * hk, float(cfg["dome_min_height_m"])) for h in cfg["dome_heights_m"]]
            legs += _dome_legs(plot.sapling_xy[k], entry, 0.45 * hk, radii, heights, cfg, k, hold)
            cur = entry
        seg = _line(cur, np.array([x_b, y]), 0.02)
        legs.append(_Leg(seg, np.full(len(seg), hold), cfg["walk_speed"], None))
    return _sample(plot, legs, cfg, t0_ns, rng)


def _sample(plot: Plot, legs: list[_Leg], cfg: dict, t0_ns: int, rng: np.random.Generator) -> Walk:
    xy = np.concatenate([leg.xy for leg in legs])
    h = np.concatenate([leg.height for leg in legs])
    speed = np.concatenate([np.full(len(leg.xy), leg.speed) for leg in legs])
    dome = np.concatenate([np.full(len(leg.xy), leg.dome) for leg in legs])
    tgt = np.concatenate(
        [np.broadcast_to(np.nan if leg.target is None else leg.target, (len(leg.xy), 3)) for leg in legs]
    )
    # path length in 3D: a height change (into or out of a dome ring) takes its time too
    ds = np.r_[0.0, np.linalg.norm(np.diff(np.c_[xy, h], axis=0), axis=1)]
    t = np.cumsum(ds / speed)
    keep = np.r_[True, np.diff(t) > 1e-9]
    xy, h, dome, tgt, t = xy[keep], h[keep], dome[keep], tgt[keep], t[keep]
    rate = float(cfg["rate_hz"])
    n = int(np.floor(t[-1] * rate)) + 1
    ts = np.arange(n) / rate
    x, y = np.interp(ts, t, xy[:, 0]), np.interp(ts, t, xy[:, 1])
    z = np.interp(ts, t, h) + ground_z(plot.terrain, np.stack([x, y], 1))
    idx = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, len(t) - 1)
    in_dome, target = dome[idx], tgt[idx]
    p = np.stack([x, y, z], 1)
    # forward: along the (smoothed) path while walking, at the sapling inside a dome
    vel = np.gradient(p, axis=0)
    vel[:, 2] = 0
    fwd = vel / np.maximum(np.linalg.norm(vel, axis=1, keepdims=True), 1e-9)
    fwd[:, 2] = -np.tan(np.deg2rad(cfg.get("walk_pitch_deg", 12.0)))
    look = target - p
    fwd = np.where(np.isnan(look).any(1, keepdims=True), fwd, look)
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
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
