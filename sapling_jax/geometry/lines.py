"""The point nearest to a bundle of 3-D lines: where a dome's optical axes converge."""

from __future__ import annotations

import numpy as np


def nearest_point_to_lines(origins: np.ndarray, directions: np.ndarray, robust_scale: float | None = None,
                           iterations: int = 20, start: np.ndarray | None = None) -> np.ndarray:
    """``argmin_p Σ ρ(‖(I − a_i a_iᵀ)(p − o_i)‖)`` over the lines ``o_i + s·a_i`` (``a_i`` normalised here).

    Without ``robust_scale`` it is the least-squares point (``ρ(r) = r²``, one linear solve). With it,
    Cauchy ``ρ`` of that scale by IRLS from ``start`` (default: the least-squares point), so lines that pass
    far from the common point — the side cameras of a rig, looking along the walk — lose their weight.
    An iteration whose system is near-singular (all lines parallel) stops the refinement.
    """
    o = np.asarray(origins, np.float64).reshape(-1, 3)
    a = np.asarray(directions, np.float64).reshape(-1, 3)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    P = np.eye(3)[None] - a[:, :, None] * a[:, None, :]
    Po = np.einsum("nij,nj->ni", P, o)
    p = np.linalg.lstsq(P.sum(0), Po.sum(0), rcond=None)[0] if start is None else np.asarray(start, np.float64)
    if robust_scale is None:
        return p
    for _ in range(iterations):
        r = np.linalg.norm(np.einsum("nij,j->ni", P, p) - Po, axis=1)
        w = 1.0 / (1.0 + (r / robust_scale) ** 2)
        A = np.einsum("n,nij->ij", w, P)
        if np.linalg.cond(A) > 1e8:
            break
        p = np.linalg.solve(A, (w[:, None] * Po).sum(0))
    return p
