"""Trajectory metrics: stamp association, absolute (ATE) and relative (RPE) pose errors.

Semantics follow evo so numbers agree with it: stamps are matched to the nearest stamp within
``max_dt`` (evo's ``matching_time_indices``, starting from the trajectory with fewer poses); ATE is
the translation part of ``T_ref⁻¹ · (S T_est)`` after the Umeyama alignment ``S`` of the estimated
positions onto the reference ones; RPE compares relative motions
``E_i = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)`` over consecutive pairs ``(i, j)`` of the estimate.
Trajectories are anything with ``t_ns`` (N,) int64 and ``T`` (N,4,4) (e.g. ``io.Trajectory``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sapling_jax.geometry import se3_inverse, so3_angle, umeyama

if TYPE_CHECKING:
    from sapling_jax.io.trajectory import Trajectory

_ALIGNS = ("sim3", "se3", "none")


def associate_stamps(t_a: np.ndarray, t_b: np.ndarray, max_dt_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(ia, ib)`` pairing each stamp of ``t_a`` with the nearest stamp of ``t_b``.

    A pair is kept when ``|t_a[ia] − t_b[ib]| ≤ max_dt_ns``; on a tie the earlier ``t_b`` stamp wins
    (as evo). Several ``t_a`` stamps may pick the same ``t_b`` stamp. ``t_b`` need not be sorted.
    """
    t_a = np.asarray(t_a, dtype=np.int64).reshape(-1)
    t_b = np.asarray(t_b, dtype=np.int64).reshape(-1)
    if len(t_a) == 0 or len(t_b) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = np.argsort(t_b, kind="stable")
    tb = t_b[order]
    hi = np.clip(np.searchsorted(tb, t_a, side="right"), 0, len(tb) - 1)
    lo = np.clip(hi - 1, 0, len(tb) - 1)
    d_hi = np.abs(tb[hi] - t_a)
    d_lo = np.abs(t_a - tb[lo])
    use_lo = d_lo <= d_hi
    best = np.where(use_lo, lo, hi)
    keep = np.minimum(d_lo, d_hi) <= max_dt_ns
    return np.flatnonzero(keep).astype(np.int64), order[best[keep]].astype(np.int64)


def _associate(est: Trajectory, ref: Trajectory, max_dt_s: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Matched indices ``(i_est, i_ref)``; ``max_dt_s=None`` pairs poses by index (KITTI, no stamps)."""
    if max_dt_s is None:
        if len(est.T) != len(ref.T):
            raise ValueError(f"index pairing needs equal lengths, got {len(est.T)} and {len(ref.T)} poses")
        idx = np.arange(len(est.T))
        return idx, idx
    max_dt_ns = int(round(max_dt_s * 1e9))
    if len(ref.t_ns) > len(est.t_ns):  # start from the shorter one so none of its poses is lost (evo)
        i_est, i_ref = associate_stamps(est.t_ns, ref.t_ns, max_dt_ns)
    else:
        i_ref, i_est = associate_stamps(ref.t_ns, est.t_ns, max_dt_ns)
    if len(i_est) == 0:
        raise ValueError(f"no stamps of the two trajectories match within {max_dt_s} s")
    return i_est, i_ref


def _stats(e: np.ndarray, unit: str) -> dict:
    return {
        f"rmse_{unit}": float(np.sqrt(np.mean(e**2))),
        f"mean_{unit}": float(np.mean(e)),
        f"median_{unit}": float(np.median(e)),
        f"std_{unit}": float(np.std(e)),
        f"min_{unit}": float(np.min(e)),
        f"max_{unit}": float(np.max(e)),
    }


def align_trajectory(est: Trajectory, ref: Trajectory, align: str = "sim3", max_dt_s: float | None = 0.01):
    """Associate and align: ``(i_est, i_ref, R, t, s)`` with ``p_ref ≈ s R p_est + t`` over the matches."""
    if align not in _ALIGNS:
        raise ValueError(f"align must be one of {_ALIGNS}, got {align!r}")
    i_est, i_ref = _associate(est, ref, max_dt_s)
    if align == "none":
        return i_est, i_ref, np.eye(3), np.zeros(3), 1.0
    R, t, s = umeyama(est.T[i_est, :3, 3], ref.T[i_ref, :3, 3], with_scale=align == "sim3")
    return i_est, i_ref, R, t, s


def ate(est: Trajectory, ref: Trajectory, align: str = "sim3", max_dt_s: float | None = 0.01) -> dict:
    """Absolute trajectory error of ``est`` against ``ref`` after an ``align`` fit (Sim(3), SE(3), none).

    Returns ``rmse_m, mean_m, median_m, std_m, min_m, max_m, n_matched`` and the alignment
    ``R`` (3×3), ``t`` (3,), ``s`` as plain lists/floats (JSON-ready). ``max_dt_s=None`` pairs by index.
    """
    i_est, i_ref, R, t, s = align_trajectory(est, ref, align, max_dt_s)
    p_est = s * est.T[i_est, :3, 3] @ R.T + t
    e = np.linalg.norm(ref.T[i_ref, :3, 3] - p_est, axis=-1)
    return {**_stats(e, "m"), "n_matched": len(e), "align": align, "R": R.tolist(), "t": t.tolist(),
            "s": float(s)}


def _pairs(P: np.ndarray, delta: float, unit: str) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive pairs ``(i, j)``: every ``delta`` frames, or each time ``delta`` metres of path are covered."""
    if unit == "frames":
        if delta < 1 or int(delta) != delta:
            raise ValueError(f"delta in frames must be a positive integer, got {delta}")
        ids = np.arange(0, len(P), int(delta))
    elif unit == "m":
        if delta <= 0:
            raise ValueError(f"delta in metres must be positive, got {delta}")
        step = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=-1)
        ids, path = [0], 0.0
        for k, d in enumerate(step, start=1):  # path resets at every kept pose (evo's filter_pairs_by_path)
            path += float(d)
            if path >= delta:
                ids.append(k)
                path = 0.0
        ids = np.asarray(ids)
    else:
        raise ValueError(f"unit must be 'frames' or 'm', got {unit!r}")
    if len(ids) < 2:
        raise ValueError(f"delta = {delta} {unit} leaves no pose pair in {len(P)} poses")
    return ids[:-1], ids[1:]


def rpe(
    est: Trajectory,
    ref: Trajectory,
    delta: float = 1,
    unit: str = "frames",
    max_dt_s: float | None = 0.01,
    align: str = "none",
) -> dict:
    """Relative pose error over consecutive pairs ``delta`` frames or metres apart (pairs from ``est``).

    ``E_ij = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)`` for reference ``Q`` and estimate ``P``; reports the translation
    ``||t(E)||`` (``*_m``) and rotation angle ``|log R(E)|`` in degrees (``*_deg``) plus ``n_pairs``.
    ``align="sim3"`` rescales ``est`` first (monocular estimates); SE(3) alignment leaves RPE unchanged.
    """
    i_est, i_ref, R, t, s = align_trajectory(est, ref, align, max_dt_s)
    P = est.T[i_est].copy()
    P[:, :3, :3] = R @ P[:, :3, :3]
    P[:, :3, 3] = s * P[:, :3, 3] @ R.T + t
    Q = ref.T[i_ref]
    i, j = _pairs(P, delta, unit)
    E = se3_inverse(se3_inverse(Q[i]) @ Q[j]) @ (se3_inverse(P[i]) @ P[j])
    e_t = np.linalg.norm(E[:, :3, 3], axis=-1)
    e_r = np.degrees(so3_angle(E[:, :3, :3]))
    return {**_stats(e_t, "m"), **_stats(e_r, "deg"), "n_pairs": len(i), "delta": delta, "unit": unit,
            "align": align}
