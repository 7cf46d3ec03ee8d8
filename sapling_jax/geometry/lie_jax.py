"""SO(3)/SE(3)/Sim(3) exp and log in JAX: jit-, vmap- and grad-safe, float32-accurate near identity.

Same conventions as the numpy modules (twists ``(rho, phi)``, Sim(3) ``(rho, phi, sigma)``,
``s = e^sigma``), batched over leading axes, dtype-preserving. Every ratio that is 0/0 at the identity
(``sin θ/θ``, ``(1 − cos θ)/θ²``, …) is evaluated with the "double where": the closed form sees a safe
``θ² = 1`` inside the small branch, so neither the value nor its gradient is NaN at exactly zero, and the
small branch uses the Taylor series (to θ⁸), which is exact to float64 round-off for ``θ² < 1e-2``.
No matrix products are used (only elementwise ops), so float32 on GPUs that run dots in TF32 keeps full
float32 precision.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

# Series to θ⁸ have a remainder < 1e-17 here; the closed forms above it lose at most ~eps/θ² ≈ 1e-5
# (float32) relative in the 1/θ³-type ratios, which multiply (phi^)² ~ θ², so ~1e-7 absolute.
_SMALL_THETA2 = 1e-2


def hat(w):
    """(…,3) → (…,3,3) skew matrix ``w^``."""
    w = jnp.asarray(w)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack([o, -z, y, z, o, -x, -y, x, o], axis=-1).reshape(*w.shape[:-1], 3, 3)


def _series(x, coeffs):
    """``Σ_k coeffs[k] x^k`` by Horner."""
    out = jnp.full_like(x, coeffs[-1])
    for c in coeffs[-2::-1]:
        out = out * x + c
    return out


def _safe(theta2):
    small = theta2 < _SMALL_THETA2
    t2 = jnp.where(small, jnp.ones_like(theta2), theta2)
    return small, t2, jnp.sqrt(t2)


def _so3_coeffs(theta2):
    """``A = sin θ/θ``, ``B = (1 − cos θ)/θ²``, ``C = (θ − sin θ)/θ³``, ``D = (1 − A/(2B))/θ²``."""
    small, t2, t = _safe(theta2)
    s, half = jnp.sin(t), jnp.sin(t / 2)
    A = jnp.where(small, _series(theta2, [1.0, -1 / 6, 1 / 120, -1 / 5040, 1 / 362880]), s / t)
    B = jnp.where(small, _series(theta2, [0.5, -1 / 24, 1 / 720, -1 / 40320, 1 / 3628800]), 2 * half**2 / t2)
    C = jnp.where(small, _series(theta2, [1 / 6, -1 / 120, 1 / 5040, -1 / 362880, 1 / 39916800]),
                  (t - s) / (t2 * t))
    # 1 − (θ/2)·cot(θ/2) over θ²; cot via cos/sin of θ/2 keeps it finite up to θ = π
    D = jnp.where(small, _series(theta2, [1 / 12, 1 / 720, 1 / 30240, 1 / 1209600]),
                  (1 - (t / 2) * jnp.cos(t / 2) / half) / t2)
    return A, B, C, D


def _mv(M, v):
    # elementwise, not a dot: GPU float32 dots may run in TF32 (10-bit mantissa)
    return jnp.sum(M * v[..., None, :], axis=-1)


def _hat2(w):
    """``(w^)² = w wᵀ − |w|² I`` without a matrix product (see ``_mv``)."""
    return w[..., :, None] * w[..., None, :] - jnp.sum(w * w, axis=-1)[..., None, None] * jnp.eye(3, dtype=w.dtype)


def so3_exp(w):
    """(…,3) rotation vector → (…,3,3): ``I + A w^ + B (w^)²``."""
    w = jnp.asarray(w)
    A, B, _, _ = _so3_coeffs(jnp.sum(w * w, axis=-1))
    K = hat(w)
    return jnp.eye(3, dtype=w.dtype) + A[..., None, None] * K + B[..., None, None] * _hat2(w)


def _R_to_quat_xyzw(R):
    """Shepperd's method (pivot on the largest of w², x², y², z²), canonical ``w ≥ 0``."""
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    cands = jnp.stack(
        [
            jnp.stack([m21 - m12, m02 - m20, m10 - m01, 1 + m00 + m11 + m22], -1),
            jnp.stack([1 + m00 - m11 - m22, m01 + m10, m02 + m20, m21 - m12], -1),
            jnp.stack([m01 + m10, 1 - m00 + m11 - m22, m12 + m21, m02 - m20], -1),
            jnp.stack([m02 + m20, m12 + m21, 1 - m00 - m11 + m22, m10 - m01], -1),
        ],
        axis=-2,
    )
    pick = jnp.argmax(jnp.stack([m00 + m11 + m22, m00, m11, m22], -1), axis=-1)
    q = jnp.take_along_axis(cands, pick[..., None, None], axis=-2)[..., 0, :]
    q = q * jnp.where(q[..., 3:] < 0, -1.0, 1.0)
    # the pivot entry is ≥ 1, so the norm is never zero
    return q / jnp.sqrt(jnp.sum(q * q, axis=-1, keepdims=True))


def so3_log(R):
    """(…,3,3) → (…,3) rotation vector, ``|w| ≤ π``: ``θ = 2 atan2(|v|, c)`` from the quaternion."""
    q = _R_to_quat_xyzw(jnp.asarray(R))
    v, c = q[..., :3], q[..., 3]
    n2 = jnp.sum(v * v, axis=-1)
    small = n2 < 1e-6
    n = jnp.sqrt(jnp.where(small, jnp.ones_like(n2), n2))
    # 2·atan(n/c)/n = (2/c)(1 − x/3 + x²/5 − x³/7) with x = n²/c² (c ≥ 0.999 in this branch)
    c_safe = jnp.where(small, c, jnp.ones_like(c))
    factor = jnp.where(small, 2 / c_safe * _series(n2 / c_safe**2, [1.0, -1 / 3, 1 / 5, -1 / 7]),
                       2 * jnp.arctan2(n, c) / n)
    return factor[..., None] * v


def _make_T(R, t):
    top = jnp.concatenate([R, t[..., None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], dtype=R.dtype), (*R.shape[:-2], 1, 4))
    return jnp.concatenate([top, bottom], axis=-2)


def se3_exp(xi):
    """(…,6) ``(rho, phi)`` → (…,4,4) ``[[exp(phi^), J_l(phi) rho], [0, 1]]``."""
    xi = jnp.asarray(xi)
    rho, phi = xi[..., :3], xi[..., 3:]
    A, B, C, _ = _so3_coeffs(jnp.sum(phi * phi, axis=-1))
    K = hat(phi)
    K2 = _hat2(phi)
    eye = jnp.eye(3, dtype=xi.dtype)
    R = eye + A[..., None, None] * K + B[..., None, None] * K2
    J = eye + B[..., None, None] * K + C[..., None, None] * K2
    return _make_T(R, _mv(J, rho))


def se3_log(T):
    """(…,4,4) → (…,6) ``(J_l⁻¹(phi) t, phi)``."""
    T = jnp.asarray(T)
    phi = so3_log(T[..., :3, :3])
    _, _, _, D = _so3_coeffs(jnp.sum(phi * phi, axis=-1))
    K = hat(phi)
    J_inv = jnp.eye(3, dtype=T.dtype) - 0.5 * K + D[..., None, None] * _hat2(phi)
    return jnp.concatenate([_mv(J_inv, T[..., :3, 3]), phi], axis=-1)


def _moments(sigma, kmax):
    """``m_k(σ) = ∫₀¹ u^k e^{σu} du``: power series for |σ| < 2, the recurrence ``(e^σ − k m_{k−1})/σ`` above.

    The series ``m_k = Σ_j σ^j/(j!(k+j+1))`` for all k at once is one product of the powers ``σ^j/j!``
    with the constant matrix ``1/(k+j+1)`` (few ops, so the traced graph and its derivatives stay small).
    """
    small = jnp.abs(sigma) < 2.0
    s_safe = jnp.where(small, 2.0 * jnp.ones_like(sigma), sigma)
    es = jnp.exp(s_safe)
    rec = [jnp.expm1(s_safe) / s_safe]
    for k in range(1, kmax + 1):
        rec.append((es - k * rec[-1]) / s_safe)
    s_in = jnp.where(small, sigma, jnp.zeros_like(sigma))
    n_terms = 26  # 2^26/26! < 2e-19
    powers = [jnp.ones_like(s_in)]
    for j in range(1, n_terms):
        powers.append(powers[-1] * s_in / j)
    j, k = np.arange(n_terms)[:, None], np.arange(kmax + 1)[None, :]
    coef = jnp.asarray(1.0 / (k + j + 1), dtype=s_in.dtype)
    series = jnp.sum(jnp.stack(powers, axis=-1)[..., :, None] * coef, axis=-2)
    return [jnp.where(small, series[..., k], rec[k]) for k in range(kmax + 1)]


def _sim3_W_coeffs(theta2, sigma):
    """``(a, b, c)`` of ``W = a I + b phi^ + c (phi^)²`` (θ-series for θ² < 1e-2, closed form above)."""
    m = _moments(sigma, 10)
    small, t2, t = _safe(theta2)
    es = jnp.exp(sigma)
    den = sigma**2 + t2  # ≥ 1e-2 outside the small branch
    # e^σ(σ sin θ − θ cos θ) + θ regrouped so nothing cancels at small σ, θ (float32 at θ ≈ 0.1)
    int_sin = (t * (2 * jnp.sin(t / 2) ** 2 - jnp.expm1(sigma) * jnp.cos(t)) + sigma * es * jnp.sin(t)) / den
    int_cos = (es * (sigma * jnp.cos(t) + t * jnp.sin(t)) - sigma) / den
    a = m[0]
    # sin(θu)/θ = Σ (−θ²)^k u^{2k+1}/(2k+1)!, (1 − cos θu)/θ² = Σ (−θ²)^k u^{2k+2}/(2k+2)!, k ≤ 4
    b_ser = sum((-theta2) ** k * m[2 * k + 1] / math.factorial(2 * k + 1) for k in range(5))
    c_ser = sum((-theta2) ** k * m[2 * k + 2] / math.factorial(2 * k + 2) for k in range(5))
    b = jnp.where(small, b_ser, int_sin / t)
    c = jnp.where(small, c_ser, (a - int_cos) / t2)
    return a, b, c


def _poly_K(x, y, z, phi):
    """``x I + y phi^ + z (phi^)²`` with (…) coefficients."""
    eye = jnp.eye(3, dtype=phi.dtype)
    return x[..., None, None] * eye + y[..., None, None] * hat(phi) + z[..., None, None] * _hat2(phi)


def sim3_W(phi, sigma):
    """``W = ∫₀¹ e^{σu} exp(u phi^) du``, the ``rho`` → translation map of ``sim3_exp``."""
    a, b, c = _sim3_W_coeffs(jnp.sum(phi * phi, axis=-1), sigma)
    return _poly_K(a, b, c, phi)


def sim3_W_inv(phi, sigma):
    """``W⁻¹`` in closed form: with ``K³ = −θ² K``, ``(aI + bK + cK²)⁻¹ = (I − (ab/Δ) K + ((b² − ac + θ²c²)/Δ) K²)/a``
    and ``Δ = (a − θ²c)² + θ²b² > 0`` — no linear solve, so its derivatives stay cheap and exact."""
    theta2 = jnp.sum(phi * phi, axis=-1)
    a, b, c = _sim3_W_coeffs(theta2, sigma)
    delta = (a - theta2 * c) ** 2 + theta2 * b**2
    return _poly_K(1 / a, -b / delta, (b**2 - a * c + theta2 * c**2) / (a * delta), phi)


def _det3(M):
    return (M[..., 0, 0] * (M[..., 1, 1] * M[..., 2, 2] - M[..., 1, 2] * M[..., 2, 1])
            - M[..., 0, 1] * (M[..., 1, 0] * M[..., 2, 2] - M[..., 1, 2] * M[..., 2, 0])
            + M[..., 0, 2] * (M[..., 1, 0] * M[..., 2, 1] - M[..., 1, 1] * M[..., 2, 0]))


def sim3_exp(xi):
    """(…,7) ``(rho, phi, sigma)`` → (…,4,4) ``[[e^σ exp(phi^), W rho], [0, 1]]``."""
    xi = jnp.asarray(xi)
    rho, phi, sigma = xi[..., :3], xi[..., 3:6], xi[..., 6]
    return _make_T(jnp.exp(sigma)[..., None, None] * so3_exp(phi), _mv(sim3_W(phi, sigma), rho))


def sim3_log(S):
    """(…,4,4) → (…,7) ``(W⁻¹ t, log R, log s)`` with ``s = det(sR)^{1/3}``."""
    S = jnp.asarray(S)
    sR = S[..., :3, :3]
    s = jnp.cbrt(_det3(sR))
    phi = so3_log(sR / s[..., None, None])
    sigma = jnp.log(s)
    return jnp.concatenate([_mv(sim3_W_inv(phi, sigma), S[..., :3, 3]), phi, sigma[..., None]], axis=-1)
