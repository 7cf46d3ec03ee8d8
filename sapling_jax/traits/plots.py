"""Figures of the traits (matplotlib, Agg): the leaf-density KDE, the skeleton/leaf/wood panels, change overlay.

Each function returns a ``Figure``; the entry points in ``experiments/`` save it. Views are side views
onto the vertical plane of the cloud's largest horizontal spread.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from sapling_jax.traits.profile import Profile  # noqa: E402

MAX_PLOT_POINTS = 150_000


def side_axis(xyz: np.ndarray) -> np.ndarray:
    """Unit horizontal direction of largest spread (the view's x axis)."""
    xy = xyz[:, :2] - xyz[:, :2].mean(axis=0)
    _, _, vt = np.linalg.svd(xy[:: max(len(xy) // 20000, 1)], full_matrices=False)
    return np.array([vt[0, 0], vt[0, 1], 0.0])


def _thin(n: int, seed: int = 0) -> np.ndarray:
    if n <= MAX_PLOT_POINTS:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, MAX_PLOT_POINTS, replace=False))


def kde_figure(profile: Profile, title: str) -> Figure:
    """Leaf density over height, the area under the curve coloured by density (heat map, as the paper)."""
    fig, ax = plt.subplots(figsize=(4, 6), dpi=120)
    z, f = profile.z_m, profile.density
    top = f.max() if f.size and f.max() > 0 else 1.0
    gradient = np.tile(np.linspace(0, 1, 256), (2, 1))
    im = ax.imshow(gradient, extent=(0, top * 1.05, z.min(), max(z.max(), 1e-3)), aspect="auto",
                   cmap="inferno_r", origin="lower", vmin=0, vmax=1)
    clip = Polygon(np.c_[np.r_[0, f, 0], np.r_[z[0], z, z[-1]]], closed=True, transform=ax.transData,
                   facecolor="none")
    ax.add_patch(clip)
    im.set_clip_path(clip)
    ax.plot(f, z, color="black", lw=1.2)
    ax.set_xlim(0, top * 1.05)
    ax.set_ylim(z.min(), max(z.max(), 1e-3))
    ax.set_xlabel("leaf density (1/m)")
    ax.set_ylabel("height above ground (m)")
    b = "n/a" if profile.bandwidth_m is None else f"{profile.bandwidth_m * 100:.1f} cm"
    ax.set_title(f"{title}\nKDE, bandwidth {b}, {profile.n_points} leaf points", fontsize=9)
    fig.tight_layout()
    return fig


def three_panel_figure(xyz: np.ndarray, nodes: np.ndarray, edges: np.ndarray, leaf: np.ndarray,
                       title: str) -> Figure:
    """Skeleton over the cloud, leaf points, wood points (side views, same axes)."""
    u = side_axis(xyz)
    sel = _thin(len(xyz))
    x, z = xyz[sel] @ u, xyz[sel, 2]
    lf = leaf[sel]
    fig, axes = plt.subplots(1, 3, figsize=(12, 6), dpi=120, sharex=True, sharey=True)
    axes[0].scatter(x, z, s=0.2, c="0.75", lw=0)
    seg = np.stack([np.c_[nodes[edges[:, 0]] @ u, nodes[edges[:, 0], 2]],
                    np.c_[nodes[edges[:, 1]] @ u, nodes[edges[:, 1], 2]]], axis=1)
    axes[0].add_collection(LineCollection(seg, colors="tab:blue", linewidths=1.0))
    axes[0].scatter(nodes @ u, nodes[:, 2], s=2, c="tab:blue", lw=0)
    axes[0].set_title("skeleton")
    axes[1].scatter(x[lf], z[lf], s=0.3, c="tab:green", lw=0)
    axes[1].set_title(f"leaf ({int(leaf.sum())} points)")
    axes[2].scatter(x[~lf], z[~lf], s=0.3, c="saddlebrown", lw=0)
    axes[2].set_title(f"wood ({int((~leaf).sum())} points)")
    for ax in axes:
        ax.set_aspect("equal")
        ax.set_xlabel("horizontal (m)")
    axes[0].set_ylabel("z (m)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return fig


def change_figure(before: np.ndarray, after: np.ndarray, lost: np.ndarray, new: np.ndarray, title: str) -> Figure:
    """Before in red, after in yellow (the paper's overlay); lost branch locations circled."""
    u = side_axis(np.vstack([before, after]))
    lost, new = np.asarray(lost, dtype=np.float64).reshape(-1, 3), np.asarray(new, dtype=np.float64).reshape(-1, 3)
    fig, ax = plt.subplots(figsize=(6, 7), dpi=120)
    b, a = before[_thin(len(before))], after[_thin(len(after), 1)]
    ax.scatter(b @ u, b[:, 2], s=0.4, c="red", lw=0, label="before")
    ax.scatter(a @ u, a[:, 2], s=0.4, c="gold", lw=0, label="after")
    if len(lost):
        ax.scatter(lost @ u, lost[:, 2], s=300, facecolors="none", edgecolors="black", lw=1.5,
                   label="lost branch")
    if len(new):
        ax.scatter(new @ u, new[:, 2], s=300, facecolors="none", edgecolors="tab:blue", lw=1.5,
                   label="new branch")
    ax.set_aspect("equal")
    ax.set_xlabel("horizontal (m)")
    ax.set_ylabel("z (m)")
    handles = [Line2D([], [], ls="", marker="o", ms=5, color=c, label=k) for c, k in (("red", "before"),
                                                                                    ("gold", "after"))]
    handles += [Line2D([], [], ls="", marker="o", ms=10, mfc="none", color=c, label=k)
                for c, k, pts in (("black", "lost branch", lost), ("tab:blue", "new branch", new)) if len(pts)]
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig
