"""Unit quaternions ↔ rotation matrices, in both component orders used by the field.

``xyzw`` (VILENS CSV/g2o, TUM, pycolmap ``Rotation3d.quat``) and ``wxyz`` (evo, PCD ``VIEWPOINT``,
COLMAP ``images.txt``). Hamilton convention: ``q = w + xi + yj + zk`` rotates ``v`` as ``q v q*``.
All functions are batched over leading axes and return float64.
"""

from __future__ import annotations

import numpy as np


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """``q / ||q||``; raises ``ValueError`` for a (near) zero quaternion, which has no rotation."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(~(n > 1e-12)):
        raise ValueError("quaternion with zero (or NaN) norm cannot be normalised")
    return q / n


def quat_canonical_xyzw(q: np.ndarray) -> np.ndarray:
    """Normalised quaternion with ``w >= 0`` (``q`` and ``-q`` are the same rotation).

    For ``w == 0`` the first non-zero of ``x, y, z`` is made positive so the choice is unique.
    """
    q = quat_normalize(q)
    sign = np.sign(q[..., 3])
    for k in range(3):  # tie-break on w == 0: first non-zero vector component positive
        sign = np.where(sign == 0, np.sign(q[..., k]), sign)
    return q * sign[..., None]


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    return np.roll(np.asarray(q, dtype=np.float64), 1, axis=-1)


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.roll(np.asarray(q, dtype=np.float64), -1, axis=-1)


def quat_xyzw_to_R(q: np.ndarray) -> np.ndarray:
    """(…,4) ``x y z w`` → (…,3,3) rotation matrix; ``q`` is normalised first."""
    x, y, z, w = np.moveaxis(quat_normalize(q), -1, 0)
    R = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return R.reshape(*R.shape[:-1], 3, 3)


def R_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """(…,3,3) rotation → (…,4) canonical ``x y z w`` (``w >= 0``).

    Shepperd's method: build the quaternion from the largest of ``w², x², y², z²`` (its row's pivot
    entry is ≥ 1, so normalising never amplifies round-off) — accurate for every angle, including near π
    where the trace formula fails.
    """
    R = np.asarray(R, dtype=np.float64)
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    # each row is 4·(pivot component)·(x, y, z, w) for the pivots w, x, y, z
    cands = np.stack(
        [
            np.stack([m21 - m12, m02 - m20, m10 - m01, 1 + m00 + m11 + m22], -1),
            np.stack([1 + m00 - m11 - m22, m01 + m10, m02 + m20, m21 - m12], -1),
            np.stack([m01 + m10, 1 - m00 + m11 - m22, m12 + m21, m02 - m20], -1),
            np.stack([m02 + m20, m12 + m21, 1 - m00 - m11 + m22, m10 - m01], -1),
        ],
        axis=-2,
    )
    # w² > x² ⟺ tr > m00 (and x² > y² ⟺ m00 > m11): the largest of (tr, m00, m11, m22) picks the pivot
    pick = np.argmax(np.stack([m00 + m11 + m22, m00, m11, m22], -1), axis=-1)
    q = np.take_along_axis(cands, pick[..., None, None], axis=-2)[..., 0, :]
    return quat_canonical_xyzw(q)


def quat_wxyz_to_R(q: np.ndarray) -> np.ndarray:
    """(…,4) ``w x y z`` → (…,3,3)."""
    return quat_xyzw_to_R(wxyz_to_xyzw(q))


def R_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(…,3,3) → (…,4) canonical ``w x y z`` (``w >= 0``)."""
    return xyzw_to_wxyz(R_to_quat_xyzw(R))


def quat_multiply_xyzw(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` (rotation ``R(a) R(b)``), ``x y z w`` order."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )
