"""Sim(3) in numpy float64: ``S = [[s R, t], [0, 1]]`` maps ``x ↦ s R x + t``.

Tangent vectors ``xi = (rho, phi, sigma)`` (7,) with ``s = e^sigma``. The group exponential of
``[[phi^ + sigma I, rho], [0, 0]]`` is ``[[e^sigma exp(phi^), W rho], [0, 1]]`` with
``W = ∫₀¹ e^{sigma u} exp(u phi^) du = a I + b phi^ + c (phi^)²``:
``a = ∫ e^{σu}``, ``b = ∫ e^{σu} sin(θu)/θ``, ``c = ∫ e^{σu} (1 − cos θu)/θ²`` (u from 0 to 1).
Batched over leading axes.
"""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry.se3 import make_T
from sapling_jax.geometry.so3 import hat, so3_exp, so3_log

_SMALL_THETA2 = 1e-6


def _moments(sigma: np.ndarray, kmax: int) -> list[np.ndarray]:
    """``m_k(σ) = ∫₀¹ u^k e^{σu} du`` for k = 0..kmax.

    A power series for |σ| < 2 (the upward recurrence cancels there), else the recurrence
    ``m_k = (e^σ − k m_{k−1})/σ``, which only damps errors once |σ| ≥ 2.
    """
    small = np.abs(sigma) < 2.0
    s_safe = np.where(small, 2.0, sigma)
    es = np.exp(sigma)
    m = [np.expm1(s_safe) / s_safe]
    for k in range(1, kmax + 1):
        m.append((es - k * m[-1]) / s_safe)
    out = []
    for k in range(kmax + 1):
        term = np.ones_like(sigma)
        series = np.zeros_like(sigma)
        for j in range(31):  # |σ|^31/31! < 1e-24 for |σ| < 2
            series = series + term / (k + j + 1)
            term = term * sigma / (j + 1)
        out.append(np.where(small, series, m[k]))
    return out


def _W_coeffs(sigma: np.ndarray, theta2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``(a, b, c)`` of ``W`` (see module doc) with a θ-series branch near θ = 0."""
    m = _moments(sigma, 6)
    small = theta2 < _SMALL_THETA2
    t2 = np.where(small, 1.0, theta2)
    t = np.sqrt(t2)
    a = m[0]
    es = np.exp(sigma)
    den = sigma**2 + t2
    # e^σ(σ sin θ − θ cos θ) + θ regrouped so nothing cancels at small σ, θ (float32 at θ ≈ 0.1)
    int_sin = (t * (2 * np.sin(t / 2) ** 2 - np.expm1(sigma) * np.cos(t)) + sigma * es * np.sin(t)) / den
    int_cos = (es * (sigma * np.cos(t) + t * np.sin(t)) - sigma) / den
    b = np.where(small, m[1] - theta2 * m[3] / 6 + theta2**2 * m[5] / 120, int_sin / t)
    c = np.where(small, m[2] / 2 - theta2 * m[4] / 24 + theta2**2 * m[6] / 720, (a - int_cos) / t2)
    return a, b, c


def sim3_W(phi: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """(…,3,3) ``W(phi, sigma)`` mapping ``rho`` to the translation of ``sim3_exp``."""
    phi = np.asarray(phi, dtype=np.float64)
    a, b, c = _W_coeffs(np.asarray(sigma, dtype=np.float64), np.sum(phi * phi, axis=-1))
    K = hat(phi)
    return a[..., None, None] * np.eye(3) + b[..., None, None] * K + c[..., None, None] * (K @ K)


def sim3_matrix(s: np.ndarray | float, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``[[s R, t], [0, 1]]`` (…,4,4) from scale (…), rotation (…,3,3), translation (…,3)."""
    s = np.asarray(s, dtype=np.float64)
    return make_T(s[..., None, None] * np.asarray(R, dtype=np.float64), t)


def sim3_decompose(S: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(…,4,4) → ``(s, R, t)`` with ``s = det(sR)^{1/3} > 0``."""
    S = np.asarray(S, dtype=np.float64)
    sR = S[..., :3, :3]
    s = np.cbrt(np.linalg.det(sR))
    if np.any(~(s > 0)):
        raise ValueError("not a Sim(3) matrix: det of the 3×3 block must be positive")
    return s, sR / s[..., None, None], S[..., :3, 3].copy()


def sim3_exp(xi: np.ndarray) -> np.ndarray:
    """(…,7) ``(rho, phi, sigma)`` → (…,4,4) similarity."""
    xi = np.asarray(xi, dtype=np.float64)
    rho, phi, sigma = xi[..., :3], xi[..., 3:6], xi[..., 6]
    t = np.einsum("...ij,...j->...i", sim3_W(phi, sigma), rho)
    return sim3_matrix(np.exp(sigma), so3_exp(phi), t)


def sim3_log(S: np.ndarray) -> np.ndarray:
    """(…,4,4) similarity → (…,7) ``(rho, phi, sigma)`` with ``|phi| ≤ π``."""
    s, R, t = sim3_decompose(S)
    sigma = np.log(s)
    phi = so3_log(R)
    rho = np.linalg.solve(sim3_W(phi, sigma), t[..., None])[..., 0]
    return np.concatenate([rho, phi, sigma[..., None]], axis=-1)


def sim3_inverse(S: np.ndarray) -> np.ndarray:
    """``S⁻¹ = [[Rᵀ/s, −Rᵀ t/s], [0, 1]]``."""
    s, R, t = sim3_decompose(S)
    Rt = np.swapaxes(R, -1, -2)
    return sim3_matrix(1.0 / s, Rt, -np.einsum("...ij,...j->...i", Rt, t) / s[..., None])


def sim3_transform_points(S: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``s R p + t`` for (…,4,4) ``S`` and (…,N,3) points."""
    S = np.asarray(S, dtype=np.float64)
    return np.asarray(p, dtype=np.float64) @ np.swapaxes(S[..., :3, :3], -1, -2) + S[..., None, :3, 3]


def sim3_adjoint(S: np.ndarray) -> np.ndarray:
    """(…,7,7) ``Ad_S = [[sR, t^ R, −t], [0, R, 0], [0, 0, 1]]`` for ``(rho, phi, sigma)``."""
    s, R, t = sim3_decompose(S)
    Ad = np.zeros((*s.shape, 7, 7))
    Ad[..., :3, :3] = s[..., None, None] * R
    Ad[..., :3, 3:6] = hat(t) @ R
    Ad[..., :3, 6] = -t
    Ad[..., 3:6, 3:6] = R
    Ad[..., 6, 6] = 1.0
    return Ad
