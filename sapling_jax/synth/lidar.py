"""LiDAR sensors by ray casting: the device's Hesai QT64-like spinning LiDAR and static TLS stations.

QT64-like: 64 beams over a 104.2° vertical field of view (−52.1°…+52.1°), ``columns`` azimuth steps per
revolution, ranges ``[min_range, max_range]``, Gaussian range noise ``range_sigma`` along the beam,
points returned in the LiDAR (= base, up to ``T_base_lidar``) frame, motion-compensated.

TLS (a phase/time-of-flight scanner on a tripod): a raster with ``angular_step_deg`` over a window toward
the target, each beam a cone of exit diameter ``exit_diameter_m`` and ``divergence_mrad``. ``footprint_rays``
sub-rays sample the footprint; their hits are grouped by range (5 cm gaps) and the strongest group (most
sub-rays) is returned — unless a second group carries comparable energy, which gives a *mixed pixel*
(energy-weighted mean range, a ghost point between the surfaces). Twigs thinner than the footprint are thus
missed or mixed, as in real TLS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import Scene


@dataclass
class LidarScan:
    """Points in the sensor frame with the true part label, face index, beam (ring) and range."""

    xyz: np.ndarray
    labels: np.ndarray
    instance: np.ndarray
    ring: np.ndarray
    range_m: np.ndarray
    intensity: np.ndarray  # albedo · |cos incidence| in [0, 1]


def qt64_directions(columns: int, beams: int = 64, fov_deg: tuple[float, float] = (-52.1, 52.1)) -> tuple:
    """Unit beam directions (beams·columns, 3) in the sensor frame and their ring index."""
    el = np.deg2rad(np.linspace(fov_deg[0], fov_deg[1], beams))
    az = 2 * np.pi * np.arange(columns) / columns
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    ring = np.repeat(np.arange(beams), columns)
    return d, ring


def spinning_scan(scene: Scene, T_W_lidar: np.ndarray, cfg: dict, rng: np.random.Generator) -> LidarScan:
    """One revolution from ``T_W_lidar``; cfg: columns, min/max_range_m, range_sigma_m, dropout."""
    d_l, ring = qt64_directions(int(cfg["columns"]))
    d_w = d_l @ T_W_lidar[:3, :3].T
    hits = scene.cast(T_W_lidar[:3, 3], d_w)
    r = hits.t
    ok = hits.hit & (r >= cfg["min_range_m"]) & (r <= cfg["max_range_m"])
    ok &= rng.random(len(r)) >= float(cfg.get("dropout", 0.0))
    r_noisy = r[ok] + rng.normal(0.0, cfg["range_sigma_m"], ok.sum())
    face = hits.face[ok]
    m = scene.mesh
    cos = np.abs(np.sum(hits.normal[ok] * d_w[ok], axis=1))
    intensity = (m.albedo[face].mean(1) * cos).astype(np.float32)
    return LidarScan(
        d_l[ok] * r_noisy[:, None], m.labels[face], m.instance[face], ring[ok], r_noisy, intensity
    )


def _footprint_offsets(n: int) -> np.ndarray:
    """``n`` points spread over the unit disc (a centre and a golden-angle spiral)."""
    k = np.arange(n)
    r = np.sqrt((k + 0.5) / n)
    a = k * np.deg2rad(137.50776)
    return np.stack([r * np.cos(a), r * np.sin(a)], 1)


def tls_scan(
    scene: Scene,
    station_W: np.ndarray,
    target_W: np.ndarray,
    half_width_m: float,
    height_m: float,
    cfg: dict,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One station aimed at a target box (centre on the ground ``target_W``, half width, height).

    Returns (xyz_W, label, instance, mixed) of the returned points.
    """
    rel = target_W - station_W
    dist = np.linalg.norm(rel[:2])
    az0 = np.arctan2(rel[1], rel[0])
    half_az = np.arctan2(half_width_m + 0.3, max(dist - half_width_m, 0.3))
    el_lo = np.arctan2(rel[2] - 0.2, dist)
    el_hi = np.arctan2(rel[2] + height_m + 0.3, max(dist - half_width_m, 0.3))
    step = np.deg2rad(cfg["angular_step_deg"])
    az = az0 + np.arange(-half_az, half_az, step)
    el = np.arange(el_lo, el_hi, step)
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    n_beam, k = len(d), int(cfg["footprint_rays"])
    # sub-rays: beam radius at range r is exit/2 + r·divergence/2; sample at the nominal range of the target
    u = np.cross(d, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(u, d)
    spread = 0.5 * cfg["divergence_mrad"] * 1e-3 + 0.5 * cfg["exit_diameter_m"] / max(dist, 0.5)
    off = _footprint_offsets(k) * spread
    sub = d[:, None] + off[None, :, 0:1] * u[:, None] + off[None, :, 1:2] * v[:, None]
    sub /= np.linalg.norm(sub, axis=-1, keepdims=True)
    hits = scene.cast(station_W, sub.reshape(-1, 3))
    t = hits.t.reshape(n_beam, k)
    face = hits.face.reshape(n_beam, k)
    t = np.where(t <= cfg["max_range_m"], t, np.inf)
    order = np.argsort(t, axis=1)
    ts = np.take_along_axis(t, order, 1)
    fs = np.take_along_axis(face, order, 1)
    # group sorted ranges: a new group starts after a gap > 5 cm
    gap = np.diff(np.where(np.isfinite(ts), ts, 1e9), axis=1) > 0.05  # misses form the last group
    group = np.concatenate([np.zeros((n_beam, 1), np.int64), np.cumsum(gap, axis=1)], 1)
    finite = np.isfinite(ts)
    n_groups = k
    counts = np.stack([((group == g) & finite).sum(1) for g in range(n_groups)], 1)
    means = np.stack(
        [
            np.where((group == g) & finite, ts, 0).sum(1) / np.maximum(counts[:, g], 1)
            for g in range(n_groups)
        ],
        1,
    )
    best = np.argmax(counts, 1)
    c_sorted = np.sort(counts, 1)
    first, second = c_sorted[:, -1], c_sorted[:, -2]
    energy_ok = first >= cfg["min_energy"] * k
    mixed = energy_ok & (second >= 0.6 * first) & (second > 0)
    r = means[np.arange(n_beam), best]
    if mixed.any():
        tot = (counts * means).sum(1) / np.maximum(counts.sum(1), 1)
        r = np.where(mixed, tot, r)
    idx = np.argmax((group == best[:, None]) & finite, 1)
    f = fs[np.arange(n_beam), idx]
    keep = energy_ok & (f >= 0)
    r = r[keep] + rng.normal(0, cfg["range_sigma_m"], keep.sum())
    xyz = station_W + d[keep] * r[:, None]
    m = scene.mesh
    return xyz, m.labels[f[keep]], m.instance[f[keep]], mixed[keep]
