"""SE(3) in numpy float64: poses ``T_a_b`` (4×4), twists ``xi = (rho, phi)`` translation first.

``exp(xi) = [[exp(phi^), J_l(phi) rho], [0, 1]]``; the adjoint acts on twists as
``Ad_T xi = log(T exp(xi) T⁻¹)``, i.e. ``Ad_T = [[R, t^ R], [0, R]]``. Batched over leading axes.
"""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry.so3 import hat, so3_exp, so3_left_jacobian, so3_left_jacobian_inv, so3_log


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(…,3,3) rotation and (…,3) translation → (…,4,4) homogeneous ``[[R, t], [0, 1]]``."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros((*shape, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def se3_hat(xi: np.ndarray) -> np.ndarray:
    """(…,6) twist → (…,4,4) Lie algebra matrix ``[[phi^, rho], [0, 0]]``."""
    xi = np.asarray(xi, dtype=np.float64)
    X = np.zeros((*xi.shape[:-1], 4, 4))
    X[..., :3, :3] = hat(xi[..., 3:])
    X[..., :3, 3] = xi[..., :3]
    return X


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """(…,6) twist ``(rho, phi)`` → (…,4,4) pose."""
    xi = np.asarray(xi, dtype=np.float64)
    rho, phi = xi[..., :3], xi[..., 3:]
    t = np.einsum("...ij,...j->...i", so3_left_jacobian(phi), rho)
    return make_T(so3_exp(phi), t)


def se3_log(T: np.ndarray) -> np.ndarray:
    """(…,4,4) pose → (…,6) twist ``(rho, phi)`` with ``|phi| ≤ π``."""
    T = np.asarray(T, dtype=np.float64)
    phi = so3_log(T[..., :3, :3])
    rho = np.einsum("...ij,...j->...i", so3_left_jacobian_inv(phi), T[..., :3, 3])
    return np.concatenate([rho, phi], axis=-1)


def se3_inverse(T: np.ndarray) -> np.ndarray:
    """``T⁻¹ = [[Rᵀ, −Rᵀ t], [0, 1]]`` (exact, no general matrix inverse)."""
    T = np.asarray(T, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_T(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def se3_compose(T_a_b: np.ndarray, T_b_c: np.ndarray) -> np.ndarray:
    """``T_a_c = T_a_b T_b_c`` (broadcasting matrix product)."""
    return np.asarray(T_a_b, dtype=np.float64) @ np.asarray(T_b_c, dtype=np.float64)


def se3_transform_points(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply ``T_a_b`` (…,4,4) to points ``p_b`` (…,N,3) → ``p_a`` (…,N,3)."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    return p @ np.swapaxes(T[..., :3, :3], -1, -2) + T[..., None, :3, 3]


def se3_adjoint(T: np.ndarray) -> np.ndarray:
    """(…,4,4) → (…,6,6) ``Ad_T = [[R, t^ R], [0, R]]`` for twists ordered ``(rho, phi)``."""
    T = np.asarray(T, dtype=np.float64)
    R, t = T[..., :3, :3], T[..., :3, 3]
    Ad = np.zeros((*T.shape[:-2], 6, 6))
    Ad[..., :3, :3] = R
    Ad[..., :3, 3:] = hat(t) @ R
    Ad[..., 3:, 3:] = R
    return Ad
