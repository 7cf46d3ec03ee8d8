"""The ground under a sapling from a LiDAR map: a lower-envelope height grid ``z_g(x, y)`` and, for the
height trait, an unbiased local ground height ``z_0`` at the stem.

Envelope: per ``cell_m`` square the ``percentile``-th height of the map points in it, then the minimum over each
3 × 3 block of cells (a cell whose lowest returns are foliage — under a dense crown — takes its lower
neighbour's ground), empty cells filled from the nearest filled one. The ground is opaque, so a
reconstruction has nothing below it: points under ``z_g − tol`` are floaters.

The envelope lies under the ground by design: the 2nd percentile of returns with range noise ``σ`` sits ≈ 2σ
low, and the 3 × 3 minimum takes the lowest cell up to 1.5 cells away (on a slope ``s``: ≈ 1.5 s·cell lower).
A height measured from it reads high by as much (demo: 2.5–4.0 cm). :func:`local_ground` fits a plane to the
ground returns around the stem instead and reads it at the stem; :func:`stem_base` finds the stem's lowest point
above a ground and :func:`ground_at_stem` puts the two together for a sapling's cloud over a LiDAR map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass
class GroundGrid:
    """``z[i, j]`` is the ground height of the cell ``origin + (i, j)·cell_m`` … ``+ cell_m`` (x by i, y by j)."""

    origin: np.ndarray
    cell_m: float
    z: np.ndarray

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """(N,) ground height under the points ``xy`` (N, 2); outside the grid, the nearest edge cell's."""
        ij = np.floor((np.asarray(xy, np.float64)[:, :2] - self.origin) / self.cell_m).astype(np.int64)
        i = np.clip(ij[:, 0], 0, self.z.shape[0] - 1)
        j = np.clip(ij[:, 1], 0, self.z.shape[1] - 1)
        return self.z[i, j]


@dataclass
class LocalGround:
    """Ground height ``z`` at ``xy`` from the plane ``z + gradient · (p − xy)`` fitted to the map's ground returns
    around it (zero gradient where the envelope stood in)."""

    z: float
    method: str
    n_points: int  # ground returns the plane was fitted to
    radius_m: float  # disc they were taken from
    rms_m: float  # robust spread of their residuals (MAD × 1.4826)
    xy: tuple[float, float] = (0.0, 0.0)
    gradient: tuple[float, float] = (0.0, 0.0)

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """The plane's height at points ``xy`` (N, ≥2), like :meth:`GroundGrid.height_at`."""
        d = np.asarray(xy, np.float64)[:, :2] - np.asarray(self.xy)
        return self.z + d @ np.asarray(self.gradient)


def local_ground(xyz: np.ndarray, xy: np.ndarray, grid: GroundGrid | None = None, radius_m: float = 0.5,
                 band_m: float = 0.15, min_points: int = 30, max_radius_m: float = 2.0,
                 rounds: int = 3) -> LocalGround:
    """Ground height ``z_0`` at ``xy`` (2,) from the map points ``xyz`` (N, 3).

    The returns within ``radius_m`` of ``xy`` (the disc grown ×1.5 up to ``max_radius_m`` until ``min_points``
    qualify) that lie less than ``band_m`` above the lower envelope ``grid`` (built from ``xyz`` when None) are
    ground candidates; the plane ``z = z_0 + a (x − x_0) + b (y − y_0)`` is fitted to them by least squares and
    refitted ``rounds`` times on the returns within ``3 σ̂`` of it (``σ̂``: MAD of the residuals, ≥ 5 mm), which
    drops the stem, low foliage and stray returns the band let in. With too few returns even in the largest disc,
    the envelope's height is returned and the method says so."""
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    xy = np.asarray(xy, np.float64).reshape(2)
    grid = grid if grid is not None else ground_grid(xyz)
    d = np.linalg.norm(xyz[:, :2] - xy, axis=1)
    xyz, d = xyz[d <= max(radius_m, max_radius_m)], d[d <= max(radius_m, max_radius_m)]  # the largest disc only
    candidate = xyz[:, 2] < grid.height_at(xyz) + band_m
    r = radius_m
    while (use := candidate & (d <= r)).sum() < min_points and r < max_radius_m:
        r = min(r * 1.5, max_radius_m)
    if use.sum() < min_points:
        z = float(grid.height_at(xy[None])[0])
        return LocalGround(z, f"lower envelope ({int(use.sum())} ground returns within {r:g} m: too few for a plane)",
                           int(use.sum()), r, float("nan"), (float(xy[0]), float(xy[1])))
    pts = xyz[use]
    A = np.c_[np.ones(len(pts)), pts[:, :2] - xy]
    inlier = np.ones(len(pts), dtype=bool)
    for _ in range(rounds + 1):
        coef = np.linalg.lstsq(A[inlier], pts[inlier, 2], rcond=None)[0]
        res = pts[:, 2] - A @ coef
        sigma = max(1.4826 * float(np.median(np.abs(res[inlier]))), 0.005)
        inlier = np.abs(res) <= 3.0 * sigma
    method = (f"plane through {int(inlier.sum())} ground returns within {r:g} m (<= {band_m:g} m above the lower "
              f"envelope, 3 sigma trimmed)")
    return LocalGround(float(coef[0]), method, int(inlier.sum()), r, sigma, (float(xy[0]), float(xy[1])),
                       (float(coef[1]), float(coef[2])))


def ground_grid(xyz: np.ndarray, cell_m: float = 0.25, percentile: float = 2.0) -> GroundGrid:
    """:class:`GroundGrid` of the map points ``xyz`` (N, 3); ValueError when there are none."""
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    if not len(xyz):
        raise ValueError("no map points to estimate the ground from")
    origin = xyz[:, :2].min(axis=0)
    ij = np.floor((xyz[:, :2] - origin) / cell_m).astype(np.int64)
    shape = tuple(ij.max(axis=0) + 1)
    flat = np.ravel_multi_index((ij[:, 0], ij[:, 1]), shape)
    order = np.lexsort((xyz[:, 2], flat))
    flat, zs = flat[order], xyz[order, 2]
    cells, start, count = np.unique(flat, return_index=True, return_counts=True)
    pick = start + np.floor(percentile / 100.0 * (count - 1)).astype(np.int64)
    z = np.full(shape, np.inf)
    z.flat[cells] = zs[pick]
    z = ndimage.minimum_filter(z, size=3, mode="nearest")
    empty = ~np.isfinite(z)
    if empty.any():
        _, (ii, jj) = ndimage.distance_transform_edt(empty, return_indices=True)
        z = z[ii, jj]
    return GroundGrid(origin, float(cell_m), z)


def stem_base(xyz: np.ndarray, centre_xy: np.ndarray, axis_radius: float = 0.1,
              ground: GroundGrid | LocalGround | None = None, band: float = 0.08, cell_m: float = 0.25) -> int | None:
    """Index of the lowest point more than ``band`` above the ground ``z_g(x, y)`` (``ground``: a grid or a local
    plane, else the cloud's lower envelope) within ``axis_radius`` of the vertical axis through ``centre_xy``: the
    stem leaving the ground at the box centre (the dome is walked around it). None where no point is that close."""
    if len(xyz) == 0:
        return None
    z_g = (ground if ground is not None else ground_grid(xyz, cell_m)).height_at(xyz)
    r = np.linalg.norm(xyz[:, :2] - np.asarray(centre_xy, np.float64)[:2], axis=1)
    near = np.flatnonzero((xyz[:, 2] > z_g + band) & (r <= axis_radius))
    return int(near[np.argmin(xyz[near, 2])]) if len(near) else None


def ground_at_stem(xyz: np.ndarray, map_xyz: np.ndarray, centre_xy: np.ndarray, grid: GroundGrid | None = None,
                   axis_radius: float = 0.1, band: float = 0.08) -> tuple[LocalGround, bool]:
    """The ground under a sapling's cloud ``xyz`` from the map points ``map_xyz`` (same frame): the plane
    (:func:`local_ground`) at the stem's base, the stem (:func:`stem_base`) being looked for within
    ``axis_radius`` of ``centre_xy`` above the plane fitted there — not above the envelope ``grid``, which on a
    slope lies so low (~9 cm at 0.1) that the ground itself would pass for the stem. Returns the ground and
    whether a stem was found (else it is the plane at ``centre_xy``); ``LocalGround.xy`` says where it was read."""
    grid = grid if grid is not None else ground_grid(map_xyz)
    at_centre = local_ground(map_xyz, centre_xy, grid)
    stem = stem_base(np.asarray(xyz, np.float64), centre_xy, axis_radius, at_centre, band)
    if stem is None:
        return at_centre, False
    return local_ground(map_xyz, np.asarray(xyz, np.float64)[stem, :2], grid), True
