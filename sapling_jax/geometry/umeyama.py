"""Umeyama (1991) least-squares similarity ``dst ≈ s R src + t`` and a RANSAC-robust variant.

With means ``μ_x, μ_y``, variance ``σ_x² = mean ||x − μ_x||²`` and covariance
``Σ_xy = mean (y − μ_y)(x − μ_x)ᵀ = U D Vᵀ``: ``R = U S Vᵀ`` with ``S = diag(1, 1, det(U)det(V))``,
``s = tr(D S)/σ_x²`` (or 1) and ``t = μ_y − s R μ_x`` (eqs. 40–42; the same as evo's
``umeyama_alignment``).
"""

from __future__ import annotations

import numpy as np

# Spread (relative to the coordinates' magnitude) below which a set is static: ~1e4 ulps, so centimetre
# clouds at UTM coordinates (5e6 m) still pass. Second/first singular value ratio below which it is collinear.
_STATIC_RTOL = 1e-12
_COLLINEAR_RTOL = 1e-9


class DegenerateError(ValueError):
    """The correspondences do not determine a rotation (fewer than 3, collinear, or static points)."""


def _fit(src: np.ndarray, dst: np.ndarray, with_scale: bool):
    """Batched closed form over leading axes: (…,N,3) → R (…,3,3), t (…,3), s (…)."""
    mu_x, mu_y = src.mean(axis=-2), dst.mean(axis=-2)
    xc, yc = src - mu_x[..., None, :], dst - mu_y[..., None, :]
    n = src.shape[-2]
    sigma_x2 = np.sum(xc * xc, axis=(-2, -1)) / n
    cov = np.swapaxes(yc, -1, -2) @ xc / n
    U, d, Vt = np.linalg.svd(cov)
    S = np.ones(d.shape)
    S[..., 2] = np.where(np.linalg.det(U) * np.linalg.det(Vt) < 0, -1.0, 1.0)
    R = (U * S[..., None, :]) @ Vt
    if with_scale:
        s = np.sum(d * S, axis=-1) / np.where(sigma_x2 > 0, sigma_x2, 1.0)
    else:
        s = np.ones(d.shape[:-1])
    t = mu_y - s[..., None] * np.einsum("...ij,...j->...i", R, mu_x)
    return R, t, s, d


def _check_spread(p: np.ndarray, name: str) -> None:
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    scale = max(float(np.abs(p).max()), 1.0)
    if sv[0] <= _STATIC_RTOL * scale * np.sqrt(len(p)):
        raise DegenerateError(f"umeyama: {name} points are static (all {len(p)} coincide); no rotation is defined")
    if sv[1] <= _COLLINEAR_RTOL * sv[0]:
        raise DegenerateError(f"umeyama: {name} points are collinear; the rotation about their line is undefined")


def _validate(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.ndim != 2 or src.shape[1] != 3 or src.shape != dst.shape:
        raise ValueError(f"umeyama: src and dst must both be (N, 3), got {src.shape} and {dst.shape}")
    if len(src) < 3:
        raise DegenerateError(f"umeyama: needs at least 3 point pairs, got {len(src)}")
    if not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        raise ValueError("umeyama: src/dst contain NaN or inf")
    return src, dst


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ``(R, t, s)`` with ``dst ≈ s R src + t`` for (N,3) correspondences.

    Raises :class:`DegenerateError` for fewer than 3 pairs, static or collinear points.
    """
    src, dst = _validate(src, dst)
    _check_spread(src, "src")
    _check_spread(dst, "dst")
    R, t, s, _ = _fit(src, dst, with_scale)
    return R, t, float(s)


def robust_umeyama(
    src: np.ndarray,
    dst: np.ndarray,
    with_scale: bool = True,
    threshold: float = 0.1,
    iterations: int = 1000,
    seed: int = 0,
    confidence: float = 0.999,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """RANSAC over minimal 3-point sets, then Umeyama refit on the inliers until they stop changing.

    A pair is an inlier when ``||s R src + t − dst|| < threshold`` (dst units). Hypotheses are drawn in
    batches and scored together; sampling stops early once ``confidence`` of an all-inlier draw is
    reached for the current inlier ratio. Returns ``(R, t, s, inliers (N,) bool)``; raises
    :class:`DegenerateError` if the inputs are degenerate or no hypothesis gets 3 non-collinear inliers.
    """
    src, dst = _validate(src, dst)
    _check_spread(src, "src")
    _check_spread(dst, "dst")
    n = len(src)
    rng = np.random.default_rng(seed)
    area_tol_x = 1e-12 * max(float(np.abs(src).max()), 1.0) ** 2
    area_tol_y = 1e-12 * max(float(np.abs(dst).max()), 1.0) ** 2
    best_count, best_cost, best_inliers = -1, np.inf, None
    drawn, needed = 0, iterations
    batch = int(np.clip(2_000_000 // n, 1, 256))  # bounds the (batch, N, 3) residual array
    while drawn < min(iterations, needed):
        k = min(batch, iterations - drawn)
        idx = rng.integers(0, n, size=(k, 3))
        drawn += k
        xs, ys = src[idx], dst[idx]
        distinct = (idx[:, 0] != idx[:, 1]) & (idx[:, 0] != idx[:, 2]) & (idx[:, 1] != idx[:, 2])
        # minimal sets spanning a (near) line in either cloud cannot fix the rotation
        area_x = np.linalg.norm(np.cross(xs[:, 1] - xs[:, 0], xs[:, 2] - xs[:, 0]), axis=-1)
        area_y = np.linalg.norm(np.cross(ys[:, 1] - ys[:, 0], ys[:, 2] - ys[:, 0]), axis=-1)
        ok = distinct & (area_x > area_tol_x) & (area_y > area_tol_y)
        if not np.any(ok):
            continue
        R, t, s, _ = _fit(xs[ok], ys[ok], with_scale)
        pred = s[:, None, None] * np.einsum("kij,nj->kni", R, src) + t[:, None, :]
        r2 = np.sum((pred - dst[None]) ** 2, axis=-1)
        inl = r2 < threshold**2
        count = inl.sum(axis=1)
        cost = np.where(inl, r2, threshold**2).sum(axis=1)  # MSAC-style tie-break
        h = int(np.lexsort((cost, -count))[0])
        if count[h] > best_count or (count[h] == best_count and cost[h] < best_cost):
            best_count, best_cost, best_inliers = int(count[h]), float(cost[h]), inl[h]
            w = best_count / n
            p_good = w**3
            if p_good >= 1.0:
                needed = drawn
            elif p_good > 0:
                needed = int(np.ceil(np.log(1 - confidence) / np.log1p(-p_good)))
    if best_inliers is None or best_count < 3:
        raise DegenerateError("robust_umeyama: no minimal set found 3 inliers; check threshold and correspondences")

    inliers = best_inliers
    for _ in range(20):
        R, t, s = umeyama(src[inliers], dst[inliers], with_scale)
        r2 = np.sum((s * src @ R.T + t - dst) ** 2, axis=-1)
        new = r2 < threshold**2
        if new.sum() < 3 or np.array_equal(new, inliers):
            break
        inliers = new
    return R, t, s, inliers
