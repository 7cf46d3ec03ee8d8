"""The forest plot: uneven terrain, mature trees (stems + foliage-cluster crowns), understorey clutter and
sapling sites, laid out so that a lawnmower walk (rows parallel to x) passes every sapling.

The terrain is a triangulated height grid; :func:`ground_z` evaluates exactly that piecewise-linear
surface, so "height above the local ground" is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh import GROUND, LEAF, OTHER, WOOD, TriMesh, concat, frusta, icosphere
from .texture import fbm

BACKDROP = 255  # instance id of the distant forest wall: seen by cameras, casts no shadows


@dataclass
class Terrain:
    """Heights ``z[i, j]`` at ``x0 + i·cell``, ``y0 + j·cell``."""

    x0: float
    y0: float
    cell: float
    z: np.ndarray


@dataclass
class Tree:
    position: np.ndarray  # (3,) stem base on the ground
    height: float
    stem_radius: float
    crown_centres: np.ndarray  # (K, 3) foliage clusters
    crown_radii: np.ndarray  # (K,)


@dataclass
class Plot:
    """Everything static in W (x east, y north, z up; origin at the plot centre)."""

    size: float
    terrain: Terrain
    trees: list[Tree]
    clutter: list[tuple[str, np.ndarray, float]]  # (kind, centre, radius)
    sapling_xy: np.ndarray  # (N, 2)
    rows_y: np.ndarray  # y of the walk rows
    row_half_length: float  # rows run over |x| ≤ this; the walk turns along x = ±row_half_length


def ground_z(t: Terrain, xy: np.ndarray) -> np.ndarray:
    """Height of the triangulated grid at ``xy`` (..., 2); cells split along the (00)–(11) diagonal."""
    xy = np.asarray(xy, np.float64)
    gx, gy = (xy[..., 0] - t.x0) / t.cell, (xy[..., 1] - t.y0) / t.cell
    n = t.z.shape[0] - 1
    i = np.clip(np.floor(gx).astype(np.int64), 0, n - 1)
    j = np.clip(np.floor(gy).astype(np.int64), 0, n - 1)
    fx, fy = gx - i, gy - j
    z00, z10, z01, z11 = t.z[i, j], t.z[i + 1, j], t.z[i, j + 1], t.z[i + 1, j + 1]
    lower = fx >= fy
    return np.where(
        lower, z00 + fx * (z10 - z00) + fy * (z11 - z10), z00 + fy * (z01 - z00) + fx * (z11 - z01)
    )


def make_terrain(size: float, cell: float, relief_m: float, seed: int) -> Terrain:
    half = size / 2 + 10.0  # margin so the walk never sees the edge
    n = int(np.ceil(2 * half / cell))
    xs = -half + cell * np.arange(n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    p = np.stack([X / 18.0, Y / 18.0, np.zeros_like(X)], -1)
    z = relief_m * 2.0 * fbm(p, 3, seed) + 0.01 * X  # rolling relief plus a gentle slope
    return Terrain(-half, -half, cell, z)


def _far(p: np.ndarray, others: list[np.ndarray], d: float) -> bool:
    return all(np.linalg.norm(p - q) >= d for q in others)


def make_plot(cfg: dict, rng: np.random.Generator) -> Plot:
    """Lay out the plot from ``cfg`` (size_m, cell_m, relief_m, row_spacing_m, n_trees, n_clutter, …)."""
    size = float(cfg["size_m"])
    terrain = make_terrain(size, float(cfg["cell_m"]), float(cfg["relief_m"]), int(rng.integers(1 << 30)))
    spacing = float(cfg["row_spacing_m"])
    n_rows = max(1, int(np.floor(size * 0.8 / spacing)) + 1)
    rows_y = (np.arange(n_rows) - (n_rows - 1) / 2) * spacing
    half = 0.4 * size
    row_half = size / 2 - float(cfg.get("row_margin_m", 3.0))
    saplings: list[np.ndarray] = []
    for k in range(int(cfg["n_saplings"])):
        for _ in range(1000):  # 2–3 m beside a row, spread along x
            row = rows_y[k % n_rows]
            side = 1 if len(rows_y) == 1 or rng.random() < 0.5 else -1
            p = np.array([rng.uniform(-half, half) * 0.8, row + side * rng.uniform(2.0, 3.0)])
            if _far(p, saplings, 6.0):
                break
        saplings.append(p)

    def free(p, clearance_row, clearance_sapling, placed, clearance_placed):
        return (
            np.min(np.abs(p[1] - rows_y)) >= clearance_row
            and not (abs(abs(p[0]) - row_half) < clearance_row and abs(p[1]) <= rows_y.max() + clearance_row)
            and _far(p, saplings, clearance_sapling)
            and _far(p, placed, clearance_placed)
        )

    trees: list[Tree] = []
    tree_xy: list[np.ndarray] = []
    for _ in range(int(cfg["n_trees"])):
        for _ in range(200):
            p = rng.uniform(-size / 2 - 4, size / 2 + 4, 2)
            if free(p, 1.8, 4.0, tree_xy, 5.0):
                break
        else:
            continue
        tree_xy.append(p)
        h = rng.uniform(12.0, 22.0)
        k = int(cfg.get("crown_clusters", 80))
        # foliage clusters inside an ellipsoid spanning the upper half of the tree
        u = rng.normal(size=(k, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        u *= rng.random((k, 1)) ** (1 / 3)
        cr = rng.uniform(3.0, 5.0)
        base = np.array([p[0], p[1], float(ground_z(terrain, p))])
        centres = base + np.array([0, 0, 0.72 * h]) + u * np.array([cr, cr, 0.28 * h])
        trees.append(Tree(base, h, rng.uniform(0.15, 0.35), centres, rng.uniform(0.5, 1.0, k)))
    clutter: list[tuple[str, np.ndarray, float]] = []
    placed: list[np.ndarray] = []
    for _ in range(int(cfg["n_clutter"])):
        for _ in range(200):
            p = rng.uniform(-size / 2 - 3, size / 2 + 3, 2)
            if free(p, 1.0, 2.5, placed + tree_xy, 1.0):
                break
        else:
            continue
        placed.append(p)
        kind = ["shrub", "shrub", "rock", "log"][int(rng.integers(4))]
        clutter.append(
            (kind, np.array([p[0], p[1], float(ground_z(terrain, p))]), float(rng.uniform(0.2, 0.6)))
        )
    return Plot(size, terrain, trees, clutter, np.array(saplings).reshape(-1, 2), rows_y, row_half)


def terrain_mesh(t: Terrain, summer: bool) -> TriMesh:
    n = t.z.shape[0]
    xs = t.x0 + t.cell * np.arange(n)
    X, Y = np.meshgrid(xs, t.y0 + t.cell * np.arange(n), indexing="ij")
    v = np.stack([X, Y, t.z], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    v00, v10, v01, v11 = i * n + j, (i + 1) * n + j, i * n + j + 1, (i + 1) * n + j + 1
    tris = np.concatenate(
        [np.stack([v00, v10, v11], -1).reshape(-1, 3), np.stack([v00, v11, v01], -1).reshape(-1, 3)]
    )
    colour = np.array([0.30, 0.27, 0.16] if summer else [0.33, 0.25, 0.17], np.float32)
    return TriMesh(v, tris, GROUND, 0, colour)


def _blobs(centres: np.ndarray, radii: np.ndarray, label: int, colour, rng, squash=1.0) -> TriMesh:
    v0, f0 = icosphere(1)
    k = len(centres)
    jitter = 1.0 + 0.15 * rng.standard_normal((k, len(v0), 1))
    v = centres[:, None] + radii[:, None, None] * v0[None] * jitter * np.array([1.0, 1.0, squash])
    f = (f0[None] + len(v0) * np.arange(k)[:, None, None]).reshape(-1, 3)
    tone = np.repeat(rng.uniform(0.8, 1.2, (k, 1)), len(f0), axis=0)
    return TriMesh(v.reshape(-1, 3), f, label, 0, np.clip(np.asarray(colour, np.float32) * tone, 0, 1))


def static_mesh(plot: Plot, season: str, rng: np.random.Generator) -> TriMesh:
    """Terrain, trees and clutter for ``season`` (oak crowns are bare in winter: only twig masses remain)."""
    leafy = season != "winter"
    parts = [terrain_mesh(plot.terrain, leafy)]
    for tr in plot.trees:
        z = np.linspace(-0.2, tr.height * 0.85, 9)
        r = tr.stem_radius * np.linspace(1.0, 0.35, 9)
        a = tr.position + np.stack([np.zeros(8), np.zeros(8), z[:-1]], 1)
        b = tr.position + np.stack([np.zeros(8), np.zeros(8), z[1:]], 1)
        v, f = frusta(a, b, r[:-1], r[1:], 12)
        parts.append(TriMesh(v, f, WOOD, 0, [0.30, 0.28, 0.25]))
        keep = np.ones(len(tr.crown_centres), bool) if leafy else rng.random(len(tr.crown_centres)) < 0.12
        colour = [0.16, 0.33, 0.10] if leafy else [0.28, 0.24, 0.20]
        parts.append(
            _blobs(tr.crown_centres[keep], tr.crown_radii[keep], LEAF if leafy else WOOD, colour, rng)
        )
    # a distant wall of forest so the horizon is trees, not the end of the world
    radius, k = plot.size / 2 + 9.0, 72
    ang = 2 * np.pi * np.arange(k + 1) / k
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], 1)
    zb = ground_z(plot.terrain, ring * 0.999) - 0.5
    a = np.c_[ring, zb][:-1]
    b = np.c_[ring, zb + 24.0][1:]
    v = np.concatenate([a, np.c_[ring[1:], zb[1:]], b, np.c_[ring[:-1], zb[:-1] + 24.0]])
    idx = np.arange(k)
    f = np.concatenate(
        [np.stack([idx, k + idx, 2 * k + idx], 1), np.stack([idx, 2 * k + idx, 3 * k + idx], 1)]
    )
    parts.append(TriMesh(v, f, OTHER, BACKDROP, [0.12, 0.2, 0.09] if leafy else [0.24, 0.21, 0.18]))
    for kind, c, r in plot.clutter:
        if kind == "shrub":
            k = 5
            cs = c + rng.normal(0, r * 0.6, (k, 3)) * [1, 1, 0.4] + [0, 0, r * 0.6]
            parts.append(
                _blobs(cs, np.full(k, r * 0.6), LEAF, [0.18, 0.30, 0.12] if leafy else [0.2, 0.26, 0.14], rng)
            )
        elif kind == "rock":
            parts.append(_blobs(c[None], np.array([r * 0.7]), OTHER, [0.45, 0.44, 0.42], rng, squash=0.6))
        else:  # a fallen log along a random direction
            d = np.array([1.0, rng.normal(0, 0.15), 0.0])  # along the rows, so it never blocks the walk
            d /= np.linalg.norm(d)
            a = c - d * 4 * r + [0, 0, 0.5 * r]
            v, f = frusta(a[None], (a + 8 * r * d)[None], np.array([0.5 * r]), np.array([0.45 * r]), 10)
            parts.append(TriMesh(v, f, WOOD, 0, [0.28, 0.22, 0.16]))
    return concat(parts)
