"""The ground under a sapling from a LiDAR map: a lower-envelope height grid ``z_g(x, y)``.

Per ``cell_m`` square the ``percentile``-th height of the map points in it, then the minimum over each
3 × 3 block of cells (a cell whose lowest returns are foliage — under a dense crown — takes its lower
neighbour's ground), empty cells filled from the nearest filled one. The ground is opaque, so a
reconstruction has nothing below it: points under ``z_g − tol`` are floaters.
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
