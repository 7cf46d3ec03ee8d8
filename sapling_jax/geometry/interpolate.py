"""Pose interpolation at int64-nanosecond stamps: SLERP on rotation, linear on translation.

For a query ``t`` between stamps ``t_i ≤ t ≤ t_{i+1}`` with ``α = (t − t_i)/(t_{i+1} − t_i)``:
``R(t) = R_i exp(α log(R_iᵀ R_{i+1}))`` and ``p(t) = (1 − α) p_i + α p_{i+1}``.
"""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry.so3 import so3_exp, so3_log


def interpolate_poses(
    t_ns: np.ndarray, T: np.ndarray, t_query_ns: np.ndarray, max_gap_ns: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``T_world_body`` (N,4,4) at stamps ``t_ns`` (N,) interpolated at ``t_query_ns`` (M,).

    A query is valid when it lies inside ``[t_ns[0], t_ns[-1]]`` and, if ``max_gap_ns`` is given, the
    bracketing stamps are at most ``max_gap_ns`` apart (a query on a stamp is always valid).
    Returns ``(T_query (M,4,4), valid (M,) bool)``; invalid queries are NaN.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    q = np.asarray(t_query_ns, dtype=np.int64).reshape(-1)
    if len(t_ns) != len(T):
        raise ValueError(f"{len(t_ns)} stamps but {len(T)} poses")
    if len(t_ns) == 0:
        raise ValueError("cannot interpolate an empty trajectory")
    if np.any(np.diff(t_ns) <= 0):
        raise ValueError("stamps must be strictly increasing to interpolate")

    out = np.full((len(q), 4, 4), np.nan)
    valid = (q >= t_ns[0]) & (q <= t_ns[-1])
    # i such that t_i ≤ q < t_{i+1}; the last stamp is bracketed by (N−2, N−1) with α = 1
    i = np.clip(np.searchsorted(t_ns, q, side="right") - 1, 0, max(len(t_ns) - 2, 0))
    j = np.minimum(i + 1, len(t_ns) - 1)
    on_stamp = valid & ((t_ns[i] == q) | (t_ns[j] == q))
    if max_gap_ns is not None:
        valid &= on_stamp | ((t_ns[j] - t_ns[i]) <= max_gap_ns)
    if not np.any(valid):
        return out, valid

    iv, jv, qv = i[valid], j[valid], q[valid]
    span = (t_ns[jv] - t_ns[iv]).astype(np.float64)
    # integer offsets first: float64 subtraction of 1.7e18-ns stamps would lose ~100 ns
    alpha = np.where(span > 0, (qv - t_ns[iv]).astype(np.float64) / np.where(span > 0, span, 1.0), 0.0)
    Ri, Rj = T[iv, :3, :3], T[jv, :3, :3]
    dR = so3_exp(alpha[:, None] * so3_log(np.swapaxes(Ri, -1, -2) @ Rj))
    res = np.zeros((len(qv), 4, 4))
    res[:, :3, :3] = Ri @ dR
    res[:, :3, 3] = (1 - alpha)[:, None] * T[iv, :3, 3] + alpha[:, None] * T[jv, :3, 3]
    res[:, 3, 3] = 1.0
    # exact copies on stamps (no round-off through log/exp)
    exact_i = qv == t_ns[iv]
    exact_j = (qv == t_ns[jv]) & ~exact_i
    res[exact_i] = T[iv[exact_i]]
    res[exact_j] = T[jv[exact_j]]
    out[valid] = res
    return out, valid
