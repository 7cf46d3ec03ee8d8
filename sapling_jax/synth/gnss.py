"""Simulated 2 Hz GNSS on the device: noise that grows under canopy, dropouts and multipath outliers.

Canopy cover ``c ∈ [0, 1]`` at the antenna is the fraction of ``sky_rays`` (a fixed pattern within 60°
of the zenith) that hit the scene. The horizontal error is a first-order Gauss–Markov process
(correlation time ``tau_s``) with standard deviation ``sigma_open_m + sigma_canopy_m·c`` plus white
noise; the vertical one is ``vertical_factor`` times larger. A fix is dropped with probability
``p_drop + p_drop_canopy·c``; an outlier (a ``outlier_m``-sized jump, as from multipath) occurs with
probability ``p_outlier``. The receiver reports a covariance from its (optimistic) own error estimate.
"""

from __future__ import annotations

import numpy as np

from sapling_jax.io import GnssFixes

from .earth import EarthAnchor
from .scene import Scene


def sky_pattern(n: int, max_zenith_deg: float = 60.0) -> np.ndarray:
    """``n`` unit directions spread over the cap within ``max_zenith_deg`` of the zenith (golden spiral)."""
    k = np.arange(n)
    cos_max = np.cos(np.deg2rad(max_zenith_deg))
    z = 1 - (k + 0.5) / n * (1 - cos_max)
    r = np.sqrt(1 - z * z)
    a = k * np.deg2rad(137.50776)
    return np.stack([r * np.cos(a), r * np.sin(a), z], 1)


def canopy_cover(scene: Scene, p_W: np.ndarray, n_rays: int = 48) -> np.ndarray:
    """Fraction of sky directions blocked above each point (N, 3)."""
    d = sky_pattern(n_rays)
    o = np.repeat(p_W + [0.0, 0.0, 0.05], n_rays, axis=0)
    blocked = scene.occluded(o, np.tile(d, (len(p_W), 1)))
    return blocked.reshape(len(p_W), n_rays).mean(1)


def simulate_gnss(
    t_ns: np.ndarray,
    antenna_W: np.ndarray,
    cover: np.ndarray,
    anchor: EarthAnchor,
    cfg: dict,
    rng: np.random.Generator,
) -> tuple[GnssFixes, dict]:
    """Fixes at the stamps ``t_ns`` of true antenna positions ``antenna_W``; returns (fixes, truth)."""
    n = len(t_ns)
    dt = np.r_[0.5, np.diff(t_ns) * 1e-9]
    sigma = cfg["sigma_open_m"] + cfg["sigma_canopy_m"] * cover
    phi = np.exp(-dt / cfg["tau_s"])
    gm = np.zeros((n, 3))
    state = rng.normal(size=3)
    for i in range(n):  # unit-variance Gauss–Markov, scaled per fix
        state = phi[i] * state + np.sqrt(1 - phi[i] ** 2) * rng.normal(size=3)
        gm[i] = state
    scale = np.stack([sigma, sigma, cfg["vertical_factor"] * sigma], 1)
    err = gm * scale + rng.normal(0, cfg["white_m"], (n, 3))
    outlier = rng.random(n) < cfg["p_outlier"]
    jump = rng.normal(size=(n, 3))
    jump *= (cfg["outlier_m"] * rng.uniform(0.5, 1.5, n) / np.linalg.norm(jump, axis=1))[:, None]
    err[outlier] += jump[outlier]
    keep = rng.random(n) >= cfg["p_drop"] + cfg["p_drop_canopy"] * cover
    meas = antenna_W + err
    lla = anchor.to_lla(meas[keep])
    reported = sigma[keep] * rng.lognormal(-0.2, 0.25, keep.sum())  # receivers are optimistic under canopy
    cov = np.zeros((keep.sum(), 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = reported**2
    cov[:, 2, 2] = (cfg["vertical_factor"] * reported) ** 2
    quality = np.where(cover[keep] < 0.3, 2, 1)
    fixes = GnssFixes(
        t_ns[keep],
        lla[:, 0],
        lla[:, 1],
        lla[:, 2],
        cov,
        quality,
        "ellipsoid",
        {"source": "sapling-jax synth"},
    )
    truth = {
        "t_ns": t_ns,
        "antenna_W": antenna_W,
        "error_W": err,
        "outlier": outlier,
        "kept": keep,
        "cover": cover,
        "sigma_m": sigma,
    }
    return fixes, truth
