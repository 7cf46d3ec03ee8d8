"""SLAM camera poses at image stamps: ``T_M_cam(t) = T_M_base(t) · T_base_cam``.

``T_M_base(t)`` is interpolated between the bracketing SLAM poses: SLERP for the rotation and, for
the position, either a straight line (``"linear"``) or a cubic Hermite curve whose tangents are the
central-difference velocities at the two poses (``"cubic"``, Catmull–Rom for non-uniform stamps).
A walker circling a sapling at radius ``r`` with a pose every ``h`` s turns ``θ = ω h`` between
poses; the chord cuts the arc by up to ``r (1 − cos θ/2) ≈ r θ² / 8`` and on average pulls the
cameras inwards by ``≈ r θ² / 12`` — a dome that looks ``θ²/12`` smaller to Umeyama. Plot preset
(1 Hz poses, true poses sampled and interpolated at the 18 domes' image stamps): linear −0.27 … −0.76 %
scale, 0.8–1.4 cm RMS on the 14 smooth windows; cubic −0.08 … +0.08 %, 0.4–0.9 cm (``O(h⁴)`` on smooth motion).
An image has no SLAM pose when it lies outside the trajectory or its bracketing poses are more than
``max_gap_ns`` apart (a gap in the SLAM output, not something to bridge by interpolation).
"""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry import interpolate_poses
from sapling_jax.io.trajectory import Trajectory

INTERPOLATIONS = ("linear", "cubic")


def hermite_positions(t_ns: np.ndarray, p: np.ndarray, t_query_ns: np.ndarray,
                      max_gap_ns: int | None = None) -> np.ndarray:
    """(M, 3) positions at ``t_query_ns`` on the C¹ cubic through ``p`` (N, 3) at ``t_ns`` (N,).

    On ``[t_i, t_{i+1}]`` with ``h = t_{i+1} − t_i`` and ``s = (t − t_i) / h``:
    ``p(s) = (2s³ − 3s² + 1) p_i + (s³ − 2s² + s) h v_i + (−2s³ + 3s²) p_{i+1} + (s³ − s²) h v_{i+1}``,
    ``v_i = (p_{i+1} − p_{i−1}) / (t_{i+1} − t_{i−1})``; one-sided at the ends and across a gap longer
    than ``max_gap_ns`` (a velocity is not carried over an outage). Queries outside ``t_ns`` are clamped.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(t_query_ns, dtype=np.int64).reshape(-1)
    if len(t_ns) < 2:
        return np.broadcast_to(p[:1], (len(q), 3)).copy()
    dt = np.diff(t_ns).astype(np.float64) * 1e-9  # seconds between poses
    step_v = np.diff(p, axis=0) / dt[:, None]
    ok = np.ones(len(dt), bool) if max_gap_ns is None else np.diff(t_ns) <= max_gap_ns
    v = np.zeros_like(p)
    # central difference where both neighbouring steps are usable, else the usable one, else none
    left = np.r_[False, ok]
    right = np.r_[ok, False]
    both = left & right
    idx = np.flatnonzero(both)
    v[idx] = (p[idx + 1] - p[idx - 1]) / ((t_ns[idx + 1] - t_ns[idx - 1]).astype(np.float64) * 1e-9)[:, None]
    only_l, only_r = left & ~right, right & ~left
    v[only_l] = step_v[np.flatnonzero(only_l) - 1]
    v[only_r] = step_v[np.flatnonzero(only_r)]
    i = np.clip(np.searchsorted(t_ns, q, side="right") - 1, 0, len(t_ns) - 2)
    h = dt[i]
    s = np.clip((q - t_ns[i]).astype(np.float64) * 1e-9 / h, 0.0, 1.0)[:, None]
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * p[i] + (s3 - 2 * s2 + s) * h[:, None] * v[i]
            + (-2 * s3 + 3 * s2) * p[i + 1] + (s3 - s2) * h[:, None] * v[i + 1])


def slam_camera_poses(
    trajectory: Trajectory, T_base_cam: np.ndarray, t_ns: np.ndarray, max_gap_ns: int | None = None,
    interpolation: str = "cubic",
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 4) ``T_M_cam`` at ``t_ns`` (N,) and the (N,) validity mask (NaN poses where invalid).

    ``T_base_cam`` is one 4×4 extrinsic or one per image (N, 4, 4) for a multi-camera rig;
    ``interpolation`` is ``"cubic"`` or ``"linear"`` for the base positions (rotations: SLERP).
    """
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")
    t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    T_base_cam = np.broadcast_to(np.asarray(T_base_cam, dtype=np.float64), (len(t_ns), 4, 4))
    if len(trajectory) == 0:
        return np.full((len(t_ns), 4, 4), np.nan), np.zeros(len(t_ns), bool)
    T_M_base, valid = interpolate_poses(trajectory.t_ns, trajectory.T, t_ns, max_gap_ns=max_gap_ns)
    valid = np.asarray(valid, bool)
    T_M_base = np.asarray(T_M_base, dtype=np.float64)
    if interpolation == "cubic" and valid.any():
        T_M_base[valid, :3, 3] = hermite_positions(trajectory.t_ns, trajectory.T[:, :3, 3], t_ns[valid], max_gap_ns)
    T_M_cam = T_M_base @ T_base_cam
    T_M_cam[~valid] = np.nan
    return T_M_cam, valid
