"""Input checks shared by levels 2–3: a bad trajectory or fix set is one :class:`InputError`.

The io readers check what they parse; these checks also cover containers built in code (the
synthetic world, tests, other stages), so the stages never start on data they cannot use.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sapling_jax.io.errors import InputError
from sapling_jax.io.gnss import GnssFixes
from sapling_jax.io.trajectory import Trajectory


def check_stamps(t_ns: np.ndarray, path: str | Path | None, what: str) -> None:
    """Stamps must be strictly increasing (no duplicates, no reordering)."""
    t_ns = np.asarray(t_ns)
    if len(t_ns) < 2:
        return
    bad = np.flatnonzero(np.diff(t_ns) <= 0)
    if len(bad):
        i = int(bad[0])
        kind = "duplicate" if t_ns[i + 1] == t_ns[i] else "unsorted"
        raise InputError(path, f"{what}: {kind} timestamps at rows {i} and {i + 1} "
                               f"({int(t_ns[i])} ns then {int(t_ns[i + 1])} ns); stamps must strictly increase")


def check_trajectory(traj: Trajectory, path: str | Path | None, what: str = "trajectory") -> None:
    """A usable trajectory: ≥ 2 poses, strictly increasing stamps, finite rigid poses."""
    if len(traj) < 2:
        raise InputError(path, f"{what}: {len(traj)} pose(s); need at least 2")
    check_stamps(traj.t_ns, path, what)
    finite = np.isfinite(traj.T).all(axis=(1, 2))
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        raise InputError(path, f"{what}: pose {i} (id {int(traj.ids[i])}) is not finite (NaN or inf)")
    R = traj.T[:, :3, :3]
    err = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2))
    if (err > 1e-3).any():
        i = int(np.argmax(err))
        raise InputError(path, f"{what}: pose {i} (id {int(traj.ids[i])}) has a non-orthonormal rotation "
                               f"(|R Rᵀ − I| = {err[i]:.2g})")


def check_fixes(fixes: GnssFixes, path: str | Path | None) -> None:
    """Fixes with strictly increasing stamps and finite lat/lon in range."""
    if len(fixes) == 0:
        raise InputError(path, "no GNSS fixes")
    check_stamps(fixes.t_ns, path, "GNSS fixes")
    ok = np.isfinite(fixes.lat_deg) & np.isfinite(fixes.lon_deg)
    ok &= (np.abs(fixes.lat_deg) <= 90) & (np.abs(fixes.lon_deg) <= 180)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise InputError(path, f"GNSS fix {i}: invalid lat/lon ({fixes.lat_deg[i]}, {fixes.lon_deg[i]})")
