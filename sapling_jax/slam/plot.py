"""Top views of the merge (trajectories in ``M1``, loop edges) and of the domes."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .domes import Dome  # noqa: E402
from .merge import MergeResult  # noqa: E402


def merge_top_view(res: MergeResult, map_xyz: np.ndarray | None = None) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(8, 7), dpi=110)
    if map_xyz is not None and len(map_xyz):
        sub = map_xyz[:: max(1, len(map_xyz) // 60_000)]
        ax.scatter(sub[:, 0], sub[:, 1], s=0.2, c="0.75", rasterized=True)
    P = np.concatenate([res.trajectories[n].positions for n in res.names])
    for n in res.names:
        p = res.trajectories[n].positions
        ax.plot(p[:, 0], p[:, 1], lw=1.2, label=n)
    for lp in res.loops:
        a, b = P[lp.s], P[lp.t]
        style = dict(color="tab:green", lw=0.6) if lp.accepted else dict(color="tab:red", lw=0.3, alpha=0.4)
        ax.plot([a[0], b[0]], [a[1], b[1]], **style)
    ax.set_aspect("equal")
    ax.set_xlabel("x in M1 (m)")
    ax.set_ylabel("y in M1 (m)")
    ax.set_title(f"{len(res.names)} sessions, loops accepted {len(res.loops_accepted)} (green) / "
                 f"rejected {len(res.loops_rejected)} (red)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def domes_top_view(trajectories: dict, domes: list[Dome]) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(8, 7), dpi=110)
    for name, traj in trajectories.items():
        p = traj.positions
        ax.plot(p[:, 0], p[:, 1], lw=0.8, alpha=0.6, label=name)
        for d in domes:
            if d.session != name:
                continue
            sel = (traj.t_ns >= d.t_start_ns) & (traj.t_ns <= d.t_end_ns)
            ax.plot(p[sel, 0], p[sel, 1], lw=2.0, color="tab:orange")
    for d in domes:
        ax.scatter([d.centre_M[0]], [d.centre_M[1]], marker="*", s=90, color="tab:green")
        ax.annotate(f"{d.sapling_id} ({d.session})", d.centre_M[:2], fontsize=7)
    ax.set_aspect("equal")
    ax.set_title(f"{len(domes)} domes (orange: dome sub-trajectories, star: centre)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
