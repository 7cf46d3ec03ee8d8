"""SO(3) in numpy float64: hat/vee, exp/log, left Jacobian, projection onto the group.

A rotation vector ``w = θ n`` (axis ``n``, angle ``θ ∈ [0, π]``) maps to
``R = exp(w^) = I + A(θ) w^ + B(θ) (w^)²`` with ``A = sin θ / θ`` and ``B = (1 − cos θ) / θ²``.
Every coefficient switches to its Taylor series near ``θ = 0``; the log goes through the quaternion
(Shepperd) so it stays accurate near ``θ = π``. Batched over leading axes.
"""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry.quaternion import R_to_quat_xyzw

# Below this θ² the closed forms lose digits to cancellation; the series (to θ⁴) are exact in float64.
_SMALL_THETA2 = 1e-6


def hat(w: np.ndarray) -> np.ndarray:
    """(…,3) → (…,3,3) skew matrix ``w^`` with ``w^ v = w × v``."""
    w = np.asarray(w, dtype=np.float64)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    o = np.zeros_like(x)
    return np.stack([o, -z, y, z, o, -x, -y, x, o], axis=-1).reshape(*w.shape[:-1], 3, 3)


def vee(W: np.ndarray) -> np.ndarray:
    """(…,3,3) skew → (…,3); uses the antisymmetric part, so it tolerates round-off."""
    W = np.asarray(W, dtype=np.float64)
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], axis=-1
    )


def _coeffs(theta2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A = sin θ/θ``, ``B = (1−cos θ)/θ²``, ``C = (θ − sin θ)/θ³`` with Taylor branches at small θ."""
    small = theta2 < _SMALL_THETA2
    t2 = np.where(small, 1.0, theta2)
    t = np.sqrt(t2)
    A = np.where(small, 1 - theta2 / 6 + theta2**2 / 120, np.sin(t) / t)
    B = np.where(small, 0.5 - theta2 / 24 + theta2**2 / 720, 2 * np.sin(t / 2) ** 2 / t2)
    C = np.where(small, 1 / 6 - theta2 / 120 + theta2**2 / 5040, (t - np.sin(t)) / (t2 * t))
    return A, B, C


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues: (…,3) rotation vector → (…,3,3) rotation matrix."""
    w = np.asarray(w, dtype=np.float64)
    A, B, _ = _coeffs(np.sum(w * w, axis=-1))
    K = hat(w)
    return np.eye(3) + A[..., None, None] * K + B[..., None, None] * (K @ K)


def so3_log(R: np.ndarray) -> np.ndarray:
    """(…,3,3) → (…,3) rotation vector with ``|w| ∈ [0, π]``.

    From the canonical quaternion ``(v, c)`` with ``c ≥ 0``: ``θ = 2·atan2(|v|, c)``, ``w = θ v/|v|``;
    ``θ/|v| → 2/c`` as ``|v| → 0``. At exactly ``θ = π`` the sign of the axis is arbitrary (both are
    the same rotation).
    """
    q = R_to_quat_xyzw(R)
    v, c = q[..., :3], q[..., 3]
    n = np.linalg.norm(v, axis=-1)
    small = n < 1e-8
    n_safe = np.where(small, 1.0, n)
    # series of 2·atan2(n, c)/n at n → 0 with c = sqrt(1 − n²) ≈ 1
    factor = np.where(small, 2.0 / c * (1 - n**2 / (3 * c**2)), 2 * np.arctan2(n, c) / n_safe)
    return factor[..., None] * v


def so3_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle ``θ ∈ [0, π]`` of (…,3,3) rotations (accurate at small and large angles)."""
    return np.linalg.norm(so3_log(R), axis=-1)


def so3_left_jacobian(w: np.ndarray) -> np.ndarray:
    """``J_l(w) = I + B w^ + C (w^)²``; it maps the SE(3) twist's ``rho`` to the translation."""
    w = np.asarray(w, dtype=np.float64)
    _, B, C = _coeffs(np.sum(w * w, axis=-1))
    K = hat(w)
    return np.eye(3) + B[..., None, None] * K + C[..., None, None] * (K @ K)


def so3_left_jacobian_inv(w: np.ndarray) -> np.ndarray:
    """``J_l⁻¹(w) = I − ½ w^ + D (w^)²`` with ``D = (1 − A/(2B))/θ²`` (series ``1/12 + θ²/720``)."""
    w = np.asarray(w, dtype=np.float64)
    theta2 = np.sum(w * w, axis=-1)
    A, B, _ = _coeffs(theta2)
    small = theta2 < _SMALL_THETA2
    D = np.where(small, 1 / 12 + theta2 / 720 + theta2**2 / 30240,
                 (1 - A / (2 * B)) / np.where(small, 1.0, theta2))
    K = hat(w)
    return np.eye(3) - 0.5 * K + D[..., None, None] * (K @ K)


def so3_project(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius) to (…,3,3) ``M`` via SVD with ``det = +1``."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    d = np.sign(np.linalg.det(U @ Vt))
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt
