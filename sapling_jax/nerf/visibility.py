"""Which back-projected points are the background or fog rather than a surface: two visibility tests.

**Box exit.** A training ray ``o + t·d`` is marched only inside the marching box ``B``; with the background at
infinity (direction only) the field cannot give the trees behind the sapling their parallax, so it paints them
as density near where the rays leave ``B`` through its sides. A point ``p = o + D·d`` of view ``j`` whose ray
leaves ``B`` through a side face lies a ray length

    g(p) = t_exit − D,        t_exit = max{t : o + t·d ∈ B}

before that exit; ``g(p) < g_min`` marks the background squeezed onto the box's far side faces. A ray leaving
through the bottom ends in the ground, which lies just above the bottom face (opaque: nothing is painted behind
it), and one leaving through the top looks up past a crown tip that may come close to the top face: for both
``g = ∞``.

**Free space (space carving).** A view ``k`` *sees through* ``p`` when its rendered median depth lies beyond it at
every pixel ``q`` of the ``(2w+1)²`` neighbourhood of ``π_k(p)``, ``D_k(q) > d_k(p) + τ_k`` with
``τ_k = τ + d_k(p)·s/f`` (``D_k = ∞`` where the view sees no surface; the neighbourhood keeps silhouettes and
grazing surfaces, whose depth changes by more than ``τ_k`` from one pixel to the next); it *observes* ``p`` when
``p`` projects inside it in front of the camera and some ``q`` is not hidden, ``D_k(q) ≥ d_k(p) − τ_k``. The
see-through fraction ``ρ(p) = #through / #observing`` is high for a floater that most views look past and ``≈ 0``
for an opaque surface; a twig thinner than a pixel is looked past by many views too (no median depth), so ``ρ`` is
a filter for thick scenes, off by default.
"""

from __future__ import annotations

import numpy as np

from .consistency import DepthMap, depth_pixels


def box_exit_gap(points: np.ndarray, origins: np.ndarray, box: np.ndarray) -> np.ndarray:
    """``g(p) = t_exit − ‖p − o‖`` for ``points (N, 3)`` seen from ``origins (N, 3)`` through the box
    ``box (2, 3)``: the ray length left inside the box beyond each point where the ray leaves through a side face
    (negative when ``p`` is beyond it), ``inf`` where it leaves through the bottom or the top."""
    d = np.asarray(points, np.float64) - origins
    t = np.linalg.norm(d, axis=1)
    d = d / np.maximum(t, 1e-12)[:, None]
    lo, hi = np.asarray(box, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo, t_hi = (lo - origins) / d, (hi - origins) / d
    # an axis the ray is parallel to bounds nothing (nan from 0/0 → +inf)
    t_out = np.where(np.isnan(t_lo), np.inf, np.maximum(t_lo, t_hi))
    side = np.argmin(t_out, axis=1) < 2  # the exit face is an x or y face
    return np.where(side, t_out.min(axis=1) - t, np.inf)


def see_through_fraction(points: np.ndarray, views: list[DepthMap], tol: float, window: int = 1
                         ) -> tuple[np.ndarray, np.ndarray]:
    """``ρ(p)`` (N,) and the number of views observing each point (N,), by the module docstring's rule."""
    through = np.zeros(len(points), np.int64)
    observing = np.zeros(len(points), np.int64)
    for view in views:
        iu, iv, front, d, bound = depth_pixels(points, view, tol)
        h, w = view.depth.shape
        centre_in = front & (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
        near, far = np.full(len(points), np.inf), np.full(len(points), -np.inf)  # min / max D over the window
        for dv in range(-window, window + 1):
            for du in range(-window, window + 1):
                u, v = np.clip(iu + du, 0, w - 1), np.clip(iv + dv, 0, h - 1)
                D = np.where(centre_in, view.depth[v, u], np.nan)
                near, far = np.fmin(near, D), np.fmax(far, D)
        seen = centre_in & (far >= d - bound)  # not hidden behind the view's surface
        observing += seen
        through += seen & (near > d + bound)
    return through / np.maximum(observing, 1), observing
