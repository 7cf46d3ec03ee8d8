"""Figures of a synthetic run as image arrays (written by the caller through ``sapling_jax.io.write_image``):
a contact sheet of camera frames and a top view of the plot with trajectories, GNSS fixes and saplings."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def contact_sheet(frames: list[np.ndarray], columns: int = 4, gap: int = 2) -> np.ndarray:
    """Frames (same size, (H, W, 3) in [0, 1]) tiled row by row on a white background."""
    h, w = frames[0].shape[:2]
    rows = int(np.ceil(len(frames) / columns))
    sheet = np.ones((rows * (h + gap) + gap, columns * (w + gap) + gap, 3), np.float32)
    for k, f in enumerate(frames):
        r, c = divmod(k, columns)
        sheet[
            gap + r * (h + gap) : gap + r * (h + gap) + h, gap + c * (w + gap) : gap + c * (w + gap) + w
        ] = f
    return sheet


def _figure_array(fig) -> np.ndarray:
    fig.canvas.draw()
    a = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return a


def top_view(top: dict) -> np.ndarray:
    """Plan view in W: terrain relief, trees, saplings, true and SLAM trajectories (mapped to W), GNSS."""
    plot = top["plot"]
    fig, ax = plt.subplots(figsize=(7.5, 7.5), dpi=110)
    t = plot.terrain
    n = t.z.shape[0]
    ext = [t.x0, t.x0 + (n - 1) * t.cell, t.y0, t.y0 + (n - 1) * t.cell]
    im = ax.imshow(t.z.T, origin="lower", extent=ext, cmap="terrain", alpha=0.45)
    fig.colorbar(im, ax=ax, shrink=0.6, label="ground height in W (m)")
    for tr in plot.trees:
        ax.add_patch(plt.Circle(tr.position[:2], 4.0, color="darkgreen", alpha=0.12))
        ax.add_patch(plt.Circle(tr.position[:2], max(tr.stem_radius, 0.3), color="saddlebrown"))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, (name, s) in zip(colours, top["sessions"].items()):
        p = s["walk"].T_W_base[:, :3, 3]
        ax.plot(p[:, 0], p[:, 1], "-", color=c, lw=1.0, label=f"{name} true")
        q = s["slam_W"][:, :3, 3]
        ax.plot(q[:, 0], q[:, 1], "--", color=c, lw=0.8, label=f"{name} SLAM (drift, in W)")
        g = s["gnss_W"]
        ax.plot(g[:, 0], g[:, 1], ".", color=c, ms=2, alpha=0.5, label=f"{name} GNSS")
    for s in top["saplings"]:
        ax.plot(*s.position_W[:2], "*", color="limegreen", mec="k", ms=14)
        ax.annotate(s.id, s.position_W[:2], xytext=(6, 6), textcoords="offset points")
    half = plot.size / 2 + 6
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ax.set_xlabel("x = east (m)")
    ax.set_ylabel("y = north (m)")
    ax.set_title("synthetic plot: trajectories, GNSS fixes, saplings (*), tree stems and crowns")
    ax.legend(fontsize=7, loc="upper right")
    return _figure_array(fig)
