"""The paper's planar map → Earth fit ``T_E_M = argmin Σ w_i ||R x_i^{xy} + t − g_i||²`` and its robust versions.

``R ∈ SO(2)`` (yaw) and ``t ∈ R²`` from the horizontal parts of map positions ``x`` and projected
fixes ``g`` (weighted 2D Kabsch, closed form); RANSAC over minimal 2-point sets rejects outlier
fixes, then iteratively re-weighted least squares with Huber weights (times the inverse horizontal
covariance of each fix where given) refines on the inliers.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import pdist


def fit_planar(x: np.ndarray, g: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Weighted 2D Kabsch: ``(R (2, 2), t (2,))`` minimising ``Σ w_i ||R x_i + t − g_i||²``."""
    x, g = np.asarray(x, np.float64)[:, :2], np.asarray(g, np.float64)[:, :2]
    w = np.ones(len(x)) if w is None else np.asarray(w, np.float64)
    w = w / w.sum()
    mx, mg = w @ x, w @ g
    H = ((x - mx) * w[:, None]).T @ (g - mg)  # Σ w x gᵀ (centred)
    # For SO(2) the optimum is the angle of (H00 + H11, H01 − H10) — no reflection case to handle.
    yaw = np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1])
    R = rot2(yaw)
    return R, mg - R @ mx


def rot2(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def residuals(x: np.ndarray, g: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, 2) horizontal residuals ``R x + t − g``."""
    return np.asarray(x)[:, :2] @ R.T + t - np.asarray(g)[:, :2]


def ransac_planar(x: np.ndarray, g: np.ndarray, threshold_m: float, iterations: int = 500,
                  seed: int = 0) -> np.ndarray:
    """Inlier mask of the best MSAC consensus (``|r| < threshold_m``) over random 2-point fits.

    A pair gives yaw ``= ∠(g_j − g_i) − ∠(x_j − x_i)`` and ``t = ḡ − R x̄``; pairs shorter than a tenth
    of the spread are skipped (their yaw is dominated by the noise). All hypotheses are scored at once.
    """
    x, g = np.asarray(x, np.float64)[:, :2], np.asarray(g, np.float64)[:, :2]
    n = len(x)
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, iterations)
    j = (i + rng.integers(1, n, iterations)) % n  # j ≠ i
    dx, dg = x[j] - x[i], g[j] - g[i]
    ok = np.linalg.norm(dx, axis=1) >= 0.1 * np.linalg.norm(np.ptp(x, axis=0))
    if not ok.any():
        return np.ones(n, bool)
    i, j, dx, dg = i[ok], j[ok], dx[ok], dg[ok]
    yaw = np.arctan2(dg[:, 1], dg[:, 0]) - np.arctan2(dx[:, 1], dx[:, 0])
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    mx, mg = 0.5 * (x[i] + x[j]), 0.5 * (g[i] + g[j])
    t = mg - np.stack([c[:, 0] * mx[:, 0] - s[:, 0] * mx[:, 1], s[:, 0] * mx[:, 0] + c[:, 0] * mx[:, 1]], -1)
    re = c * x[:, 0] - s * x[:, 1] + t[:, :1] - g[:, 0]  # (H, N) Easting residual of every hypothesis
    rn = s * x[:, 0] + c * x[:, 1] + t[:, 1:] - g[:, 1]
    r = np.hypot(re, rn)
    # MSAC cost: truncated squared residual — ties in inlier count go to the tighter fit.
    best = int(np.argmin(np.minimum(r, threshold_m) ** 2 @ np.ones(n)))
    return r[best] < threshold_m


def huber_weights(r: np.ndarray, delta: float) -> np.ndarray:
    """IRLS weights of the Huber loss on residual norms ``r``: 1 inside ``delta``, ``delta/r`` outside."""
    r = np.asarray(r, np.float64)
    return np.where(r <= delta, 1.0, delta / np.maximum(r, 1e-12))


def huber_refine(x: np.ndarray, g: np.ndarray, R: np.ndarray, t: np.ndarray, delta_m: float,
                 prior_w: np.ndarray | None = None, iterations: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IRLS with Huber weights (× ``prior_w``, e.g. inverse fix variance) from ``(R, t)``; returns ``(R, t, w)``."""
    prior_w = np.ones(len(x)) if prior_w is None else np.asarray(prior_w, np.float64)
    w = prior_w
    for _ in range(iterations):
        w = prior_w * huber_weights(np.linalg.norm(residuals(x, g, R, t), axis=1), delta_m)
        R_new, t_new = fit_planar(x, g, w)
        done = np.abs(R_new - R).max() < 1e-12 and np.abs(t_new - t).max() < 1e-9
        R, t = R_new, t_new
        if done:
            break
    return R, t, w


def planar_to_T(R2: np.ndarray, t2: np.ndarray, tz: float = 0.0) -> np.ndarray:
    """Lift the planar fit to a 4×4 ``T_E_M``: yaw about Up, horizontal shift ``t2``, height offset ``tz``."""
    T = np.eye(4)
    T[:2, :2] = R2
    T[:2, 3] = t2
    T[2, 3] = tz
    return T


def baseline_m(x: np.ndarray) -> float:
    """Horizontal extent: the largest distance between two of the points (on ≤ 2000 of them)."""
    x = np.asarray(x, np.float64)[:, :2]
    if len(x) > 2000:
        x = x[np.linspace(0, len(x) - 1, 2000).astype(int)]
    return float(pdist(x).max()) if len(x) >= 2 else 0.0
