"""Skeleton ``K`` by Laplacian-based contraction (Cao et al. 2010, the algorithm of PC-Skeletor's LBC).

Each iteration solves, for the contracted positions ``P^{t+1}`` (N, 3),

    [W_L L^t; W_H] P^{t+1} = [0; W_H P^t]     (least squares: (L W_L² L + W_H²) P = W_H² P^t)

with ``L^t, M^t`` the robust point-cloud Laplacian and lumped mass of ``P^t`` (Sharp & Crane 2020,
``robust_laplacian``), ``W_L ← s_L W_L`` (clipped) and ``W_H = W_H⁰ √(M⁰ / M^t)`` (Cao's one-ring
area ratio; clipped), until the mean mass ratio ``mean M^t / mean M⁰`` of the free points falls below the
termination ratio.

Points already on a curve are frozen (``linear_freeze``): where the input's k-NN covariance is linear,
``σ = λ₁ / (λ₁ + λ₂ + λ₃) ≥ τ``, the row gets ``W_L = 0`` and ``W_H = max_attraction``. A bare twig sampled at the
voxel is its own skeleton; contracting it only slides its points along the axis into clumps (on the sparse
winter clouds of the synthetic plot the plain contraction kept 23–31 % of the true axes within 1.5 cm, from
87–93 % before contracting), while leaves and the stem (not linear) still contract. ``None``: PC-Skeletor.

Unlike PC-Skeletor the cloud is re-centred and scaled to a fixed bounding-box diagonal (1.6, as the
original MATLAB code) before contracting, so the weights mean the same thing for a 0.5 m sapling and a
13 m tree, and far-from-origin (UTM) coordinates lose no precision.

Cost: one ``robust_laplacian`` build per step (~30 µs CPU per point, single-threaded; ~85 % of the time on a leafy
14k-point cloud) sets the ≈ 0.38–0.43 ms CPU per contracted point. ``laplacian: one_ring``
(:mod:`sapling_jax.traits.laplacian`, ~10–15 µs per point at k 16) halves it (median 0.19 vs 0.38 ms on the 22
truth clouds, same load) at the same bifurcation counts there, but misplaces the junctions of the analytic tube
tree by 11–12 cm, so robust stays the default: clipping the negative weights of a collapsed tube's sliver fans
slides its points along the axis, and signed weights, which keep the forks, stop the leafy clouds contracting
(``configs/traits/skeleton/accurate.yaml``). The robust mass of the
collapsing cloud is what ends the iterations, and it needs the full-resolution build: a stale ``L^t, M^t``
over-contracts, cluster means stop the ratio falling (see ``configs/traits/skeleton/accurate.yaml``).
``stall_ratio`` stops the clouds whose ratio levels off (bare twigs) early. ``tiles`` builds ``L^t`` on slabs in
parallel processes (the binding holds the GIL): rows equal the one-piece build's to < 10⁻³ on an uncollapsed
cloud; on a collapsing one the build is not even invariant to the order of the points, and the slabs differ from
it less than a permuted one-piece build does.

The build's result and cost depend on the order of the points: ``point_order: morton`` (a Z-order curve) costs
~12 % less CPU per step than the voxel grid's order (random +18 %), but any other order re-draws the build's
noise on a collapsing cloud (22 truth clouds: deg3 within 10 % 12-15/22, mean |err| 9.1-13.0 % over five
orders against 14/22, 8.7 % for the input order the constants were fitted under): off
(``configs/traits/skeleton/accurate.yaml``).
"""

from __future__ import annotations

import sys
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass
from functools import partial
from multiprocessing import current_process, get_all_start_methods, get_context

import numpy as np
import open3d as o3d
import robust_laplacian
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.spatial import cKDTree
from tqdm import tqdm

from sapling_jax.traits.laplacian import one_ring_laplacian


@dataclass(frozen=True)
class LbcParams:
    """Operating point of the contraction (defaults: PC-Skeletor's LBC; ``down_sample`` in metres)."""

    down_sample: float = 0.008
    init_contraction: float = 1.0
    init_attraction: float = 0.5
    max_contraction: float = 2048.0
    max_attraction: float = 1024.0
    amplification: float | None = None  # None: PC-Skeletor's "auto" schedule by point count
    termination_ratio: float = 0.003
    max_iterations: int = 20
    n_neighbors: int = 30
    laplacian: str = "robust"  # "robust": robust_laplacian (PC-Skeletor's); "one_ring": Cao et al.'s (laplacian.py)
    nonnegative: bool = True  # one_ring: negative edge weights set to 0 (False: signed cotangent weights)
    outlier_neighbors: int = 20
    outlier_std_ratio: float = 2.0
    normalised_diagonal: float = 1.6
    max_points: int = 200_000  # the voxel is grown until at most this many points are contracted
    linear_freeze: float | None = None  # τ on σ = λ₁/Σλ: input points this linear stay put (None: none)
    linear_neighbors: int = 10
    max_sheets: float | None = None  # a cloud with fewer sheet points than this share has no broad leaves: ...
    bare_freeze: float = 0.7  # ... there points with σ >= this are frozen ...
    min_curves: float = 0.0  # ... if at least this share of the points reach it (a cloud of curves, not of blobs)
    leaf_off: bool = False  # the cloud is bare wood (its leaf mask: measure.leaf_off_cloud): leaf_off_points ...
    leafoff_neighbors: int = 7  # ... freezes σ >= bare_freeze over this many neighbours ...
    leafoff_min_curves: float = 0.4  # ... where this share of the points reach σ >= bare_freeze (linear_neighbors)
    stall_ratio: float | None = None  # stop once the mass ratio fell by less than this share (None: off) ...
    stall_window: int = 3  # ... over this many iterations
    tiles: int = 1  # build L on this many slabs, all but one in worker processes (1: one piece, in-process)
    tile_rings: int = 3  # slab margin: steps of the k-NN graph
    tile_min_points: int = 2500  # ... and only where every slab gets at least this many points
    point_order: str = "input"  # order of the points given to the build: "input" (the voxel grid's), "morton" ...
    order_seed: int = 0  # ... or "random" (a permutation seeded by this + the point count: the build's order noise)

    def __post_init__(self) -> None:  # refused before any work, not at the first build
        if self.laplacian not in ("robust", "one_ring"):
            raise ValueError(f"laplacian must be 'robust' or 'one_ring', not {self.laplacian!r}")
        if self.point_order not in ("input", "morton", "random"):
            raise ValueError(f"point_order must be 'input', 'morton' or 'random', not {self.point_order!r}")


@dataclass
class Contraction:
    """Result of the contraction: ``points`` (sampled cloud) and ``contracted`` (the skeleton cloud)."""

    points: np.ndarray  # (M, 3) float64, input frame
    contracted: np.ndarray  # (M, 3) float64, input frame
    iterations: int
    mass_ratio: float  # mean M^t / mean M^0 of the free points at the end
    voxel_m: float  # voxel actually used (>= down_sample when max_points forced it)
    n_frozen: int = 0  # points kept in place (already linear)
    leaf_off: bool = False  # frozen by the leaf-off rule (:func:`leaf_off_points`)


def auto_amplification(n: int) -> float:
    """PC-Skeletor's step-wise contraction amplification ``s_L`` for ``n`` points."""
    if n < 1000:
        return 1.0
    if n < 10_000:
        return 2.0
    if n < 1_000_000:
        return 5.0
    return 8.0


def voxel_down_sample(xyz: np.ndarray, voxel: float) -> np.ndarray:
    """Mean of the points in each occupied voxel of edge ``voxel`` (no-op for ``voxel <= 0``)."""
    if voxel <= 0 or len(xyz) == 0:
        return xyz
    keys = np.floor((xyz - xyz.min(axis=0)) / voxel).astype(np.int64)
    dims = keys.max(axis=0) + 1
    if float(np.prod(dims.astype(np.float64))) < 2.0**62:  # one int64 per voxel, in the rows' lexicographic order
        _, inverse, counts = np.unique((keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2],
                                       return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.stack([np.bincount(inverse, weights=xyz[:, d], minlength=len(counts)) for d in range(3)], axis=1)
    return sums / counts[:, None]


def sample_for_contraction(xyz: np.ndarray, p: LbcParams) -> tuple[np.ndarray, float]:
    """Voxel down-sampling, statistical outlier removal; returns the points and the voxel used."""
    voxel = p.down_sample
    pts = voxel_down_sample(xyz, voxel)
    while len(pts) > p.max_points:
        voxel = max(voxel, 1e-4) * (len(pts) / p.max_points) ** 0.5 * 1.05
        pts = voxel_down_sample(xyz, voxel)
    if p.outlier_neighbors and p.outlier_std_ratio and len(pts) > p.outlier_neighbors:
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        _, keep = pcd.remove_statistical_outlier(nb_neighbors=p.outlier_neighbors, std_ratio=p.outlier_std_ratio)
        pts = pts[np.asarray(keep, dtype=np.int64)]
    return pts, voxel


def morton_order(xyz: np.ndarray, bits: int = 10) -> np.ndarray:
    """Permutation of ``xyz`` (N, 3) along the Z-order (Morton) curve of a ``2^bits`` grid over its bounding cube.

    ``robust_laplacian``'s build walks each point's neighbours and the triangles of their fans: with the points in
    space-filling-curve order the neighbours' data lie close in memory (build CPU 43-65 -> 38-51 us per point on
    a leafy 14k-point cloud, randomly permuted 51-79)."""
    q = np.floor((xyz - xyz.min(axis=0)) / max(float(np.ptp(xyz, axis=0).max()), 1e-300) * (2**bits - 1))
    q = q.astype(np.uint64)
    code = np.zeros(len(xyz), dtype=np.uint64)
    for b in range(bits):
        for d in range(3):
            code |= ((q[:, d] >> np.uint64(b)) & np.uint64(1)) << np.uint64(3 * b + d)
    return np.argsort(code, kind="stable")


def point_order(pts: np.ndarray, p: LbcParams) -> np.ndarray:
    """The order in which the contraction hands the points to the build (``p.point_order``)."""
    if p.point_order == "input":
        return np.arange(len(pts))
    if p.point_order == "morton":
        return morton_order(pts)
    if p.point_order == "random":
        return np.random.default_rng(p.order_seed + len(pts)).permutation(len(pts))
    raise ValueError(f"point_order must be 'input', 'morton' or 'random', not {p.point_order!r}")


def _eigen(xyz: np.ndarray, k: int) -> np.ndarray:
    """(N, 3) eigenvalues ``λ₁ ≥ λ₂ ≥ λ₃`` of each point's k-NN scatter matrix."""
    k = min(k, len(xyz))
    _, j = cKDTree(xyz).query(xyz, k=k)
    Q = xyz[j] - xyz[j].mean(axis=1, keepdims=True)
    return np.clip(np.linalg.eigvalsh(np.einsum("nki,nkj->nij", Q, Q)), 0.0, None)[:, ::-1]


def linearity(xyz: np.ndarray, k: int) -> np.ndarray:
    """``σ = λ₁ / (λ₁ + λ₂ + λ₃)`` of each point's k-NN covariance (1: on a line, 1/3: isotropic)."""
    return _sigma(_eigen(xyz, k))


def _sigma(ev: np.ndarray) -> np.ndarray:
    return ev[:, 0] / np.maximum(ev.sum(axis=1), 1e-300)


def sheet_share(ev: np.ndarray) -> float:
    """Share of sheet points, planarity ``(√λ₂ − √λ₃) / √λ₁ > ½`` (Demantké et al. 2011): broad leaves."""
    s = np.sqrt(ev)
    return float(np.mean(s[:, 1] - s[:, 2] > 0.5 * s[:, 0]))


def linear_points(xyz: np.ndarray, k: int, tau: float, max_sheets: float | None = None,
                  bare_tau: float = 0.7, min_curves: float = 0.0) -> np.ndarray:
    """Points on a curve: ``σ ≥ τ``, or ``σ ≥ bare_tau`` in a cloud without broad leaves (a share of sheet
    points, :func:`sheet_share`, below ``max_sheets``) that is made of curves (at least ``min_curves`` of its
    points reach ``σ ≥ bare_tau``).

    A thin twig sampled near the voxel is not straight within k neighbours everywhere (bends, a sibling in the
    neighbourhood): ``σ`` dips below ``τ`` along it, and those stretches are contracted into their neighbours,
    retracting whole twigs (bare winter twigs; the conifer's needled twigs). Broad leaves reach ``σ ≥ bare_tau``
    too (narrow leaves, edges), so the lower threshold only holds where the cloud has none: sheets are 28–47 %
    of the points of the synthetic leafy broadleaf saplings, 13–15 % of the conifer's, 11–21 % of the bare ones.
    A NeRF export has no sheets either (3–6 %), but it is noisy surface, not curves: 3–11 % of its points reach
    ``σ ≥ 0.7`` against 29–32 % on the conifer and 48–63 % on bare saplings; freezing them there multiplied the
    demo NeRF clouds' bifurcations by 5–8 (314 and 341 against truth 30 and 45)."""
    ev = _eigen(xyz, k)
    sigma = _sigma(ev)
    if max_sheets is not None and sheet_share(ev) < max_sheets and np.mean(sigma >= bare_tau) >= min_curves:
        return sigma >= min(bare_tau, tau)
    return sigma >= tau


def leaf_off_points(xyz: np.ndarray, p: LbcParams) -> np.ndarray | None:
    """The frozen points of a cloud known to be bare wood (``p.leaf_off``), or None where the rule does not hold.

    It holds on a cloud of thin twigs, sampled as chains of voxels: at least ``leafoff_min_curves`` of its points
    reach ``σ ≥ bare_freeze`` over ``linear_neighbors`` (bare saplings 42–64 %; the analytic tube tree, whose
    tubes are surfaces at the voxel, 2–27 %). Then the points with ``σ ≥ bare_freeze`` over ``leafoff_neighbors``
    are frozen, whatever the sheet share (bare saplings read 11–25 % "sheets", about ``max_sheets``). The last
    twigs of a leafless sapling are 5–8 voxels long: ``linear_neighbors`` reach into the parent, their ``σ`` drops
    and they contract into it."""
    if not p.leaf_off or p.linear_freeze is None:
        return None
    if np.mean(linearity(xyz, p.linear_neighbors) >= p.bare_freeze) < p.leafoff_min_curves:
        return None
    return linearity(xyz, p.leafoff_neighbors) >= min(p.bare_freeze, p.linear_freeze)


def _laplacian(P: np.ndarray, k: int, tiles: int = 1, pool: Executor | None = None,
               rings: int = 3) -> tuple[sp.csr_matrix, np.ndarray]:
    """Robust Laplacian ``L`` and lumped mass ``M`` of ``P``, in one piece or on ``tiles`` slabs (see
    :func:`tile_sets`): each slab's interior rows come from a build on the slab plus its margin, slabs other
    than the first on ``pool``; off-diagonals are symmetrised and ``L_ii = −Σ_j L_ij`` keeps the row sums 0."""
    if tiles <= 1 or len(P) < 4 * tiles * (k + 1):
        return _tile_laplacian(P, k)
    sets = tile_sets(P, tiles, k, rings)
    jobs = [pool.submit(_tile_laplacian, P[e], k, f) if pool is not None else None for e, _, f in sets[1:]]
    parts = [_tile_laplacian(P[sets[0][0]], k, sets[0][2])] + [
        j.result() if j is not None else _tile_laplacian(P[e], k, f) for j, (e, _, f) in zip(jobs, sets[1:])]
    rows, cols, vals, m = [], [], [], np.empty(len(P))
    for (ext, inner, _), (Lt, mt) in zip(sets, parts):
        Lt = Lt.tocoo()
        keep = inner[Lt.row] & (Lt.row != Lt.col)
        rows.append(ext[Lt.row[keep]])
        cols.append(ext[Lt.col[keep]])
        vals.append(Lt.data[keep])
        m[ext[inner]] = mt[inner]
    off = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(len(P),) * 2)
    off = (off + off.T) * 0.5
    return (off - sp.diags(np.asarray(off.sum(axis=1)).ravel())).tocsr(), m


def laplacian_of(P: np.ndarray, p: LbcParams, pool: Executor | None = None,
                 tiles: int = 1) -> tuple[sp.csr_matrix, np.ndarray]:
    """``L^t, M^t`` of ``P`` by the configured build: ``robust`` (optionally tiled) or ``one_ring``."""
    if p.laplacian == "one_ring":
        return one_ring_laplacian(P, p.n_neighbors, nonnegative=p.nonnegative)
    if p.laplacian != "robust":
        raise ValueError(f"laplacian must be 'robust' or 'one_ring', not {p.laplacian!r}")
    return _laplacian(P, p.n_neighbors, tiles=tiles, pool=pool, rings=p.tile_rings)


def _tile_laplacian(P: np.ndarray, k: int, mollify: float = 1.0) -> tuple[sp.csr_matrix, np.ndarray]:
    L, M = robust_laplacian.point_cloud_laplacian(P, mollify_factor=1e-5 * mollify, n_neighbors=min(k, len(P) - 1))
    return L.tocsr(), np.asarray(M.diagonal(), dtype=np.float64)


def tile_sets(P: np.ndarray, tiles: int, k: int, rings: int = 3) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Slabs of equal point count along the longest axis of ``P``: per slab the indices ``ext`` of its points
    plus a margin, the mask ``inner`` (over ``ext``) of its own points, and the factor ``ℓ̄ / ℓ̄_t`` of the mean
    one-ring edge length (estimated by the mean 6-NN distance) of the whole cloud over the slab's.

    A row of ``L`` depends on the point's k-NN, on the points that have it among their k-NN (the local Delaunay
    triangles of both make its one-ring) and on the intrinsic flips of that ring, so the margin is ``rings``
    steps of the symmetrised k-NN graph (the same ``k`` as the build) out of the slab. The build mollifies by
    ``δ = 10⁻⁵ ℓ̄``, the mean edge length of the mesh it is given: on a collapsing cloud (degenerate triangles)
    a slab's own ``ℓ̄_t`` changed rows and masses everywhere, so each slab's factor is rescaled to the cloud's."""
    axis = int(np.argmax(np.ptp(P, axis=0)))
    slab = np.empty(len(P), dtype=np.int64)
    for t, part in enumerate(np.array_split(np.argsort(P[:, axis], kind="stable"), tiles)):
        slab[part] = t
    d, nn = cKDTree(P).query(P, k=min(k + 1, len(P)), workers=-1)
    spacing = d[:, 1:min(7, d.shape[1])].mean(axis=1)  # ~ the one-ring edge length
    out = []
    for t in range(tiles):
        inner = slab == t
        ext = inner.copy()
        for _ in range(rings):
            reached = ext[nn].any(axis=1)  # has a point of ext among its k-NN
            reached[nn[ext].ravel()] = True  # is among the k-NN of a point of ext
            ext |= reached
        idx = np.flatnonzero(ext)
        out.append((idx, inner[idx], float(spacing[idx].mean())))
    return [(idx, inner, float(spacing.mean()) / s) for idx, inner, s in out]


def _solve(L: sp.csr_matrix, w_l: float | np.ndarray, w_h: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Least-squares step: (L W_L² L + W_H²) P' = W_H² P (L symmetric), one factorisation for all three columns.

    The system is SPD: SuperLU in symmetric mode (minimum degree on A + Aᵀ, diagonal pivots) factors it as a
    Cholesky would: 1.0–1.5× less CPU than the unsymmetric COLAMD LU on the plot clouds, same P to 10⁻⁶."""
    if np.ndim(w_l) == 0:
        A = (L @ L) * (w_l * w_l) + sp.diags(w_h * w_h)
    else:
        A = L @ sp.diags(w_l * w_l) @ L + sp.diags(w_h * w_h)
    lu = sla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return lu.solve((w_h * w_h)[:, None] * P)


def stalled(ratios: list[float], p: LbcParams) -> bool:
    """The mass ratio fell by less than ``stall_ratio`` over the last ``stall_window`` iterations: the free
    points only slide along the curves they already lie on (bare twigs, where most points are frozen and the
    ratio levels off far above the termination ratio)."""
    w = p.stall_window
    return p.stall_ratio is not None and len(ratios) > w and ratios[-1] > (1.0 - p.stall_ratio) * ratios[-1 - w]


def _pool(tiles: int) -> Executor | None:
    """Worker processes for all slabs but the first (forked: the workers need only numpy and robust_laplacian,
    whose build holds the GIL, so threads would run one at a time). None in a daemonic process (a
    ``multiprocessing.Pool`` worker may not start processes) and where JAX is loaded (its threads make a fork
    unsafe): the slabs are then built one after another in this process, to the same numbers."""
    if tiles <= 1 or current_process().daemon or "jax" in sys.modules:
        return None
    method = "fork" if "fork" in get_all_start_methods() else None
    return ProcessPoolExecutor(max_workers=tiles - 1, mp_context=get_context(method))


def contract(xyz: np.ndarray, p: LbcParams = LbcParams(), progress: bool = False) -> Contraction:
    """Contract the (down-sampled) cloud ``xyz`` (N, 3) onto its curve skeleton."""
    pts, voxel = sample_for_contraction(np.asarray(xyz, dtype=np.float64), p)
    if len(pts) < 8:
        raise ValueError(f"{len(pts)} points left after down-sampling to {voxel} m; need at least 8")
    centre = pts.mean(axis=0)
    extent = np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))
    if extent <= 0:
        raise ValueError("all points coincide")
    scale = p.normalised_diagonal / extent
    order = point_order(pts, p)
    P = (pts[order] - centre) * scale
    amp = p.amplification if p.amplification is not None else auto_amplification(len(P))

    frozen = leaf_off_points(P, p)
    leaf_off = frozen is not None
    if frozen is None:
        frozen = (np.zeros(len(P), dtype=bool) if p.linear_freeze is None else
                  linear_points(P, p.linear_neighbors, p.linear_freeze, p.max_sheets, p.bare_freeze, p.min_curves))
    free = ~frozen
    tiles = p.tiles if len(P) >= p.tiles * p.tile_min_points and p.laplacian == "robust" else 1
    pool = _pool(tiles)
    try:
        lap = partial(laplacian_of, p=p, pool=pool, tiles=tiles)
        L, m = lap(P)
        m0 = m.copy()
        w_l = p.init_contraction * 1e3 * np.sqrt(m0.mean())
        w_h = np.full(len(P), p.init_attraction)
        ratio, it, ratios = 1.0, 0, [1.0]
        bar = tqdm(total=p.max_iterations, desc="contraction", disable=not progress, leave=False)
        while it < p.max_iterations and ratio > p.termination_ratio and free.any() and not stalled(ratios, p):
            try:
                P_new = _solve(L, np.where(frozen, 0.0, w_l) if frozen.any() else w_l,
                               np.where(frozen, p.max_attraction, w_h), P)
            except RuntimeError:  # SuperLU: "Factor is exactly singular" (a degenerate L^t of a collapsed cloud)
                break
            if not np.all(np.isfinite(P_new)):
                break  # singular system: keep the last good positions (as PC-Skeletor)
            P, it = P_new, it + 1
            bar.update(1)
            try:
                L, m = lap(P)
            except (RuntimeError, np.linalg.LinAlgError):  # a fully collapsed cloud's Laplacian can fail to build
                break
            ratio = float(m[free].mean() / m0[free].mean())
            ratios.append(ratio)
            w_l = float(np.clip(w_l * amp, 0.1, p.max_contraction))
            safe = np.maximum(m, 1e-12 * m0.mean())
            w_h = np.clip(p.init_attraction * np.sqrt(m0 / safe), 0.1, p.max_attraction)
        bar.close()
    finally:
        if pool is not None:
            pool.shutdown()
    contracted = np.empty_like(P)
    contracted[order] = P / scale + centre  # back to the order of ``pts``
    return Contraction(pts, contracted, it, ratio, voxel, int(frozen.sum()), leaf_off)
