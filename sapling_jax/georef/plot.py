"""Top view of a geo-reference: fixes (inliers/outliers) against the fitted trajectory in ``E``."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .fit import GeorefResult  # noqa: E402


def top_view(res: GeorefResult, title: str = "") -> plt.Figure:
    """Figure in Easting/Northing relative to the first fix (coordinates in the axis labels' EPSG)."""
    g, inl = res.residuals["g"], res.residuals["inlier"]
    o = g[0, :2]
    p = res.trajectory_E.positions[:, :2] - o
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1.2, label="trajectory · T_E_M")
    ax.scatter(*(g[inl, :2] - o).T, s=8, color="tab:green", label=f"fixes, inliers ({int(inl.sum())})")
    if (~inl).any():
        ax.scatter(*(g[~inl, :2] - o).T, s=14, marker="x", color="tab:red", label=f"outliers ({int((~inl).sum())})")
    ax.set_aspect("equal")
    ax.set_xlabel(f"Easting − {o[0]:.1f} m (EPSG:{res.epsg})")
    ax.set_ylabel(f"Northing − {o[1]:.1f} m")
    ax.set_title(title or f"geo-reference: rmse {res.rmse_m:.2f} m, yaw {res.yaw_deg:.1f}°")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
