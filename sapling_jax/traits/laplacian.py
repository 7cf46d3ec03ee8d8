"""One-ring point-cloud Laplacian of Cao et al. 2010 (the original LBC's), vectorised over (N, k) arrays.

For each point ``p_i`` with k-NN ``q_j = p_j − p_i``: project the ``q_j`` onto the PCA tangent plane of the
neighbourhood, take the point's Delaunay one-ring (its fan of triangles) among the projected neighbours, and
weight each edge with the cotangents of the 3D triangles,

    L_ij = −(cot α_ij + cot β_ij) / 2,   L_ii = −Σ_j L_ij,   M_i = A_i / 3   (A_i: the area around p_i).

Cao et al. take only each fan's edges at its centre and symmetrise, ``L ← (L + Lᵀ) / 2``; the default here,
closer to ``robust_laplacian``, lets every fan triangle add to all three of its edges and vertices, divided by
3 (a triangle lies in up to 3 fans; Sharp & Crane's tufted cover of the fans), and sets negative weights to 0
(an intrinsic Delaunay triangulation has none). ``L`` is positive semi-definite with zero row sums, and
``L x ≈ 2 H n M`` for the coordinate functions ``x`` (``H`` the mean curvature, ``n`` the outward normal).

The one-ring without a Delaunay per point: ``j`` is a Delaunay neighbour of the origin iff its bisector
half-plane ``{x : x·d_j ≤ 1}``, ``d_j = 2 q_j / |q_j|²`` (the polar dual), bounds the Voronoi cell of the
origin, i.e. iff ``d_j`` is a vertex of ``conv({0} ∪ {d_j})``. The duals sorted by angle form a star-shaped
polygon around the origin whose hull vertices are never reflex, so dropping all reflex vertices at once and
repeating until none is left gives the hull in a few vectorised passes. An angular gap > π makes the origin
a hull vertex: a boundary point, whose open ring keeps both ends and has no triangle across the gap.

Why not ``robust_laplacian`` here: its build (tufted cover of the k-NN Delaunay fans, intrinsic Delaunay
flips, single-threaded C++ holding the GIL) costs ~30 µs CPU per point at k = 30 and is rebuilt every
contraction step, ~85 % of the accurate skeleton's time; this build is a handful of numpy passes over
(N, k) arrays. It is selectable beside it (``laplacian: robust | one_ring`` in the skeleton configs).
Measured in the contraction (``configs/traits/skeleton/accurate.yaml``, 22 truth clouds): only the variant
closest to ``robust_laplacian`` keeps its accuracy, k 16 with the fans' triangles as a tufted soup and
non-negative weights (the defaults here); Cao's own signed, centre-only weights or k 10–12 lose it.
Edge lengths are mollified as Sharp & Crane 2020 do (a global ``ε`` added to every length so that each
fan triangle satisfies the triangle inequality by ``δ = mollify × the mean edge length``): the contracting
cloud is full of degenerate triangles.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree


def knn(P: np.ndarray, k: int) -> np.ndarray:
    """(N, k) indices of the ``k`` nearest other points of each point (a coincident twin counts, itself not)."""
    _, nn = cKDTree(P).query(P, k=k + 1)
    own = nn == np.arange(len(P))[:, None]
    own[~own.any(axis=1), -1] = True  # itself lost among coincident twins: drop the farthest instead
    return np.take_along_axis(nn, np.argsort(own, axis=1, kind="stable")[:, :k], axis=1)


def tangent_frames(Q: np.ndarray) -> np.ndarray:
    """(N, 3, 2) orthonormal tangent bases: the two principal axes of each (k, 3) neighbourhood ``Q``."""
    C = Q - Q.mean(axis=1, keepdims=True)
    _, V = np.linalg.eigh(np.matmul(C.transpose(0, 2, 1), C))
    return V[:, :, [2, 1]]


def _jump(ptr: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """Follow each pointer (N, k) past dead positions to the next alive one (pointer jumping; −1 stays)."""
    while True:
        dead = (ptr >= 0) & ~np.take_along_axis(alive, np.maximum(ptr, 0), axis=1)
        if not dead.any():
            return ptr
        ptr = np.where(dead, np.take_along_axis(ptr, np.maximum(ptr, 0), axis=1), ptr)


def one_ring(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Delaunay one-ring of the origin among the (N, k, 2) projected neighbours ``uv``.

    Returns the angular order (N, k) of the neighbours, the mask (N, k) of ring members in that order, and
    ``nxt`` (N, k): for each ring member the position of the next one counter-clockwise (−1 at the open end of
    a boundary ring). The triangles of the fan are ``(i, order[m], order[nxt[m]])``."""
    n, k = uv.shape[:2]
    theta = np.arctan2(uv[..., 1], uv[..., 0])
    order = np.argsort(theta, axis=1)
    theta = np.take_along_axis(theta, order, axis=1)
    gaps = np.diff(np.concatenate([theta, theta[:, :1] + 2 * np.pi], axis=1), axis=1)
    cyclic = gaps.max(axis=1) < np.pi
    start = np.where(cyclic, 0, (np.argmax(gaps, axis=1) + 1) % k)  # a boundary ring starts after its gap
    order = np.take_along_axis(order, (np.arange(k)[None, :] + start[:, None]) % k, axis=1)
    r2 = np.maximum((uv * uv).sum(axis=2), 1e-300)
    dx = np.take_along_axis(2.0 * uv[..., 0] / r2, order, axis=1)
    dy = np.take_along_axis(2.0 * uv[..., 1] / r2, order, axis=1)
    pos = np.arange(k)[None, :]
    prv = np.broadcast_to(pos - 1, (n, k)).copy()
    nxt = np.broadcast_to(pos + 1, (n, k)).copy()
    prv[:, 0] = np.where(cyclic, k - 1, -1)  # a boundary ring's ends are open (and hull vertices)
    nxt[:, -1] = np.where(cyclic, 0, -1)
    alive = np.ones((n, k), dtype=bool)
    act = np.arange(n)  # rows that may still hold a reflex vertex
    while len(act):
        al, x, y, p, q = alive[act], dx[act], dy[act], prv[act], nxt[act]
        pi, qi = np.maximum(p, 0), np.maximum(q, 0)
        ax, ay = np.take_along_axis(x, pi, axis=1), np.take_along_axis(y, pi, axis=1)
        cx, cy = np.take_along_axis(x, qi, axis=1), np.take_along_axis(y, qi, axis=1)
        turn = (x - ax) * (cy - y) - (y - ay) * (cx - x)
        reflex = al & (p >= 0) & (q >= 0) & (turn <= 0)
        # a cyclic ring keeps 3 members (only degenerate fans, coincident or collinear points, would lose them)
        reflex &= ~(cyclic[act] & (al.sum(axis=1) - reflex.sum(axis=1) < 3))[:, None]
        hit = reflex.any(axis=1)
        act, al, p, q = act[hit], al[hit] & ~reflex[hit], p[hit], q[hit]
        alive[act], prv[act], nxt[act] = al, _jump(p, al), _jump(q, al)
    return order, alive, np.where(alive, nxt, -1)


def _fans(P: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Neighbours in angular order (N, k), ring mask (N, k) and next ring position (N, k) of every point."""
    n = len(P)
    k = min(k, n - 1)
    if k < 2:
        raise ValueError(f"{n} points: a one-ring needs at least 3")
    nn = knn(P, k)
    Q = P[nn] - P[:, None, :]
    order, ring, nxt = one_ring(np.matmul(Q, tangent_frames(Q)))
    return np.take_along_axis(nn, order, axis=1), ring, nxt


def fan_triangles(P: np.ndarray, k: int = 16) -> np.ndarray:
    """(T, 3) triangles ``(i, j, j')`` of every point's Delaunay fan among its ``k`` projected neighbours."""
    P = np.asarray(P, dtype=np.float64)
    nn, ring, nxt = _fans(P, k)
    tri = ring & (nxt >= 0)
    i = np.broadcast_to(np.arange(len(P))[:, None], tri.shape)[tri]
    return np.stack([i, nn[tri], np.take_along_axis(nn, np.maximum(nxt, 0), axis=1)[tri]], axis=1)


def cotan_laplacian(P: np.ndarray, tri: np.ndarray, mollify: float = 1e-5, nonnegative: bool = True,
                    soup: bool = True) -> tuple[sp.csr_matrix, np.ndarray]:
    """Cotangent Laplacian ``L`` (N × N, symmetric, rows sum to 0; PSD when ``nonnegative``) and lumped mass
    ``M`` (N,) of the fan triangles ``tri`` (T, 3) at the positions ``P`` (the fans of other positions, as Cao
    et al.'s MATLAB code keeps the input's one-rings through the contraction, or of ``P`` itself).

    ``soup``: every fan triangle adds to all three of its edges and vertices, divided by 3 (each triangle lies
    in up to 3 fans), as Sharp & Crane's tufted cover of the fans; else only the fan centre's edges and mass
    (Cao et al.). ``nonnegative``: weights ``w_ij < 0`` are set to 0 (an intrinsic Delaunay triangulation, as
    ``robust_laplacian`` builds, has none). That breaks the linear precision of sliver fans (a neighbour near the
    middle of the opposite edge, as on a tube collapsing onto its axis): the long edge's negative weight is
    dropped, the short edges' large positive ones (~ l / h) stay, and ``L x`` gets an axial part
    (``tests/test_laplacian.py``). Signed weights keep it, but ``L`` is then indefinite."""
    P = np.asarray(P, dtype=np.float64)
    n = len(P)
    i, j, jn = tri.T
    la = np.linalg.norm(P[j] - P[i], axis=1)  # edge i–j
    lb = np.linalg.norm(P[jn] - P[i], axis=1)  # edge i–j'
    lc = np.linalg.norm(P[jn] - P[j], axis=1)  # edge j–j'
    delta = mollify * float(np.concatenate([la, lb, lc]).mean()) if len(la) else 0.0
    slack = np.minimum(np.minimum(la + lb - lc, lb + lc - la), lc + la - lb)
    eps = max(0.0, float(np.max(delta - slack, initial=0.0)))
    la, lb, lc = la + eps, lb + eps, lc + eps
    s = 0.5 * (la + lb + lc)
    area = np.sqrt(np.maximum(s * (s - la) * (s - lb) * (s - lc), 0.0))
    four_a = np.maximum(4.0 * area, 1e-300)
    cot_jn = (lb * lb + lc * lc - la * la) / four_a  # at j', opposite edge i–j
    cot_j = (la * la + lc * lc - lb * lb) / four_a  # at j, opposite edge i–j'
    cot_i = (la * la + lb * lb - lc * lc) / four_a  # at i, opposite edge j–j'
    if soup:  # every fan triangle, all three edges and vertices; each triangle is in up to 3 fans
        a, b, w = np.concatenate([i, i, j]), np.concatenate([j, jn, jn]), np.concatenate([cot_jn, cot_j, cot_i]) / 6
        W = sp.coo_matrix((np.concatenate([w, w]), (np.concatenate([a, b]), np.concatenate([b, a]))),
                          shape=(n, n)).tocsr()
        m = np.bincount(np.concatenate([i, j, jn]), weights=np.tile(area, 3), minlength=n) / 9.0
    else:
        W = sp.coo_matrix((np.concatenate([cot_jn, cot_j]) * 0.5, (np.concatenate([i, i]), np.concatenate([j, jn]))),
                          shape=(n, n)).tocsr()
        W = (W + W.T) * 0.5
        m = np.bincount(i, weights=area, minlength=n) / 3.0
    if nonnegative:
        W.data = np.maximum(W.data, 0.0)
    L = sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W
    return L.tocsr(), m


def one_ring_laplacian(P: np.ndarray, k: int = 16, mollify: float = 1e-5, nonnegative: bool = True,
                       soup: bool = True) -> tuple[sp.csr_matrix, np.ndarray]:
    """:func:`cotan_laplacian` on the fans of ``P`` itself (:func:`fan_triangles`)."""
    return cotan_laplacian(P, fan_triangles(P, k), mollify, nonnegative, soup)
