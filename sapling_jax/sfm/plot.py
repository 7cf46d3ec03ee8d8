"""The dome figure: aligned SfM camera centres against the reference (SLAM) centres."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure  # no pyplot: no global figure registry, no GUI backend

from sapling_jax.sfm.pipeline import SfmResult


def plot_dome(res: SfmResult, title: str = "") -> Figure:
    """Top (x–y) and side (x–z) views in local coordinates: sparse points, both centre sets, residuals.

    Residual lines (aligned SfM centre → reference centre) are drawn 20× longer than they are.
    """
    off = res.frames.offset
    sfm = res.frames.T_frame_cam[:, :3, 3]
    ref = res.centres_ref - off
    pts = res.points.xyz - off if len(res.points) else np.zeros((0, 3))
    has_all = np.all(np.isfinite(ref), axis=1)
    cams = np.concatenate([sfm, ref[has_all]])
    pad = 0.4 * float(np.ptp(cams, axis=0).max()) + 0.2
    lo, hi = cams.min(0) - pad, cams.max(0) + pad  # the dome, not the far background points
    pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
    if len(pts) > 20000:
        pts = pts[np.random.default_rng(0).choice(len(pts), 20000, replace=False)]
    fig = Figure(figsize=(11, 5.2))
    axes = fig.subplots(1, 2)
    for ax, (i, j, name) in zip(axes, [(0, 1, "top (x–y)"), (0, 2, "side (x–z)")]):
        if len(pts):
            ax.scatter(pts[:, i], pts[:, j], s=0.3, c="0.7", label="sparse points", rasterized=True)
        has = np.all(np.isfinite(ref), axis=1)
        for a, b in zip(sfm[has], ref[has]):
            e = a + 20.0 * (b - a)
            ax.plot([a[i], e[i]], [a[j], e[j]], "-", c="tab:red", lw=0.6)
        ax.scatter(ref[has, i], ref[has, j], s=14, marker="o", facecolors="none", edgecolors="tab:blue",
                   label="reference (SLAM) cameras; red: residual ×20")
        ax.scatter(sfm[res.inliers, i], sfm[res.inliers, j], s=8, c="tab:orange", label="SfM cameras (aligned)")
        if np.any(~res.inliers & has):
            out = ~res.inliers & has
            ax.scatter(sfm[out, i], sfm[out, j], s=22, marker="x", c="k", label="Umeyama outliers")
        ax.set_xlim(lo[i], hi[i])
        ax.set_ylim(lo[j], hi[j])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("yz"[j - 1] + " [m]")
        ax.set_title(name)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=7)
    s = res.stats
    fig.suptitle(f"{title}  {s.get('mode', '')}: {s['n_registered']}/{s['n_images']} registered, "
                 f"scale {s['scale']:.4g}, RMSE {s['align_rmse_m']:.4g} ({s['n_inliers']} inliers)", fontsize=10)
    fig.tight_layout()
    return fig
