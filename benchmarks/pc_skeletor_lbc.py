"""PC-Skeletor's LBC contraction, timed beside ours on the same clouds and the same machine.

    python benchmarks/pc_skeletor_lbc.py [WORLD ...] [--limit N] [--out /tmp/pc_skeletor_lbc.json]

REFERENCES.md gives PC-Skeletor's cost as ≈ 1.1–1.7 ms per point on some 2-core CPU; `pc-skeletor` itself does not
install on current Python/numpy, so this script re-states its contraction loop (``LBC.extract_skeleton`` with its
``__least_squares_sparse``, defaults of ``LBC``) to time it here, on the points our contraction gets (voxel 8 mm,
statistical outliers removed: :func:`sapling_jax.traits.skeleton.sample_for_contraction`):

- each step builds ``L, M = robust_laplacian.point_cloud_laplacian(P, mollify_factor=1e-5, n_neighbors=30)``;
- solves the normal equations of ``[L W_L; W_H] P' = [0; W_H P]`` with ``AᵀA`` formed explicitly and one
  ``spsolve(AᵀA, Aᵀb_c, permc_spec='COLAMD')`` per coordinate ``c`` (three LU factorisations of one matrix);
- ``W_L ← clip(s_L W_L, 0.1, 2048)`` with the "auto" ``s_L`` by point count, ``W_H ← clip(W_H √(M⁰/M), 0.1, 1024)``
  (cumulative, as there), stopping when the mean mass ratio of the *previous* build falls below 0.003, when the
  positions stop changing, after 20 steps or when a build fails.

The cloud is only re-centred (PC-Skeletor works in the input coordinates; the Laplacian is translation-invariant).
Our side is :func:`sapling_jax.traits.skeleton.contract` at ``configs/traits/skeleton/accurate.yaml`` (frozen linear
points, scale normalisation, one symmetric factorisation per step). Both are timed per cloud back to back, CPU
(``time.process_time``) and wall; the ratio is the figure the issue's "≥ 10× faster" goal is about. Topology and
pruning are not timed on either side (they cost < 5 % of ours).

Measured 2026-12-14 (2-core Xeon, the test suite running beside it; 22 truth clouds of /tmp/demo_run/world and
/tmp/plotw): PC-Skeletor's loop 0.21–0.64 ms CPU per contracted point (median 0.47; 20 steps on 16 clouds, 6–9 where
the leafy clouds collapse), ours 0.16–0.35 (median 0.24): ours 1.0–3.8× faster in CPU (median 1.5×), 1.0–4.4× in
wall. The gain is the steps (ours stop at 7–10 on the leafy clouds where PC-Skeletor's lagging mass test runs 20);
on the bare and needled clouds both run 20 and on the large leafy ones both 6–10, and there both pay the same
``robust_laplacian`` build per step (~86 % of ours). Against REFERENCES.md's 1.1–1.7 ms ours reads 4.6–7.1× at its
median.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import robust_laplacian
import scipy.sparse as sp
import scipy.sparse.linalg as sla
import yaml

from sapling_jax.io import InputError, read_cloud, run_main
from sapling_jax.traits.skeleton import LbcParams, auto_amplification, contract, sample_for_contraction

ROOT = Path(__file__).resolve().parents[1]


def pc_skeletor_contract(P: np.ndarray, max_steps: int = 20, termination: float = 0.003) -> tuple[np.ndarray, int]:
    """PC-Skeletor's LBC contraction loop of ``P`` (N, 3) at its defaults; returns the positions and the steps."""
    build = lambda X: robust_laplacian.point_cloud_laplacian(X, mollify_factor=1e-5, n_neighbors=30)  # noqa: E731
    L, M = build(P)
    m0 = M.diagonal().copy()
    m_last = m0
    w_h = np.full(len(P), 0.5)
    w_l = 1.0 * 1e3 * np.sqrt(m0.mean()) * np.ones(len(P))
    amp = auto_amplification(len(P))
    steps = 0
    while m_last.mean() / m0.mean() > termination:
        A = sp.vstack([L @ sp.diags(w_l), sp.diags(w_h)]).tocsc()
        b = np.vstack([np.zeros_like(P), w_h[:, None] * P])
        AtA, Atb = (A.T @ A).tocsc(), A.T @ b
        P_new = np.column_stack([sla.spsolve(AtA, Atb[:, c], permc_spec="COLAMD") for c in range(3)])
        if np.isnan(P_new).all() or np.array_equal(P_new, P):
            break
        P = P_new
        w_l = np.clip(w_l * amp, 0.1, 2048.0)
        w_h = np.clip(w_h * np.sqrt(m0 / M.diagonal()), 0.1, 1024.0)
        m_last = M.diagonal()
        steps += 1
        try:
            L, M = build(P)
        except RuntimeError:
            break
        if steps == max_steps:
            break
    return P, steps


def timed(fn, *args):
    """``fn(*args)``, its CPU seconds and its wall seconds."""
    c, w = time.process_time(), time.perf_counter()
    out = fn(*args)
    return out, time.process_time() - c, time.perf_counter() - w


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("worlds", nargs="*", type=Path, default=[Path("/tmp/demo_run/world"), Path("/tmp/plotw")])
    ap.add_argument("--limit", type=int, default=None, help="at most this many clouds")
    ap.add_argument("--out", type=Path, default=Path("/tmp/pc_skeletor_lbc.json"))
    args = ap.parse_args()
    cfg = yaml.safe_load((ROOT / "configs/traits/skeleton/accurate.yaml").read_text())
    p = LbcParams(**{k: v for k, v in cfg.items() if k in LbcParams.__dataclass_fields__})
    clouds = []
    for w in args.worlds:
        found = sorted((w / "ground_truth").glob("saplings/*/*/cloud.ply"))
        if not found:
            raise InputError(w, "no truth clouds (ground_truth/saplings/*/*/cloud.ply): make a world with synth")
        clouds += found
    rows = []
    for path in clouds[: args.limit]:
        xyz = read_cloud(path).xyz
        pts, _ = sample_for_contraction(xyz, p)
        (_, steps_pc), cpu_pc, wall_pc = timed(pc_skeletor_contract, pts - pts.mean(axis=0))
        ours, cpu_us, wall_us = timed(contract, xyz, p)
        n = len(pts)
        row = {"cloud": str(path), "n_input": len(xyz), "n_contracted": n, "pc_steps": steps_pc,
               "our_steps": ours.iterations, "pc_cpu_ms_per_pt": 1e3 * cpu_pc / n,
               "our_cpu_ms_per_pt": 1e3 * cpu_us / n,
               "pc_wall_ms_per_pt": 1e3 * wall_pc / n, "our_wall_ms_per_pt": 1e3 * wall_us / n,
               "cpu_ratio": cpu_pc / cpu_us, "wall_ratio": wall_pc / wall_us}
        rows.append(row)
        print(f"{path.parent.parent.name}/{path.parent.name} {n:6d} pts: PC-Skeletor {row['pc_cpu_ms_per_pt']:.3f} ms "
              f"CPU/pt ({steps_pc} steps), ours {row['our_cpu_ms_per_pt']:.3f} ({ours.iterations} steps): "
              f"{row['cpu_ratio']:.1f}x CPU, {row['wall_ratio']:.1f}x wall", flush=True)
    med = {k: float(np.median([r[k] for r in rows])) for k in rows[0] if k.endswith(("ms_per_pt", "ratio"))}
    print(f"median over {len(rows)} clouds: PC-Skeletor {med['pc_cpu_ms_per_pt']:.3f} ms CPU per contracted point "
          f"(REFERENCES.md: 1.1-1.7 ms on another 2-core machine), ours {med['our_cpu_ms_per_pt']:.3f}; "
          f"ours {med['cpu_ratio']:.1f}x faster in CPU (range {min(r['cpu_ratio'] for r in rows):.1f}-"
          f"{max(r['cpu_ratio'] for r in rows):.1f}x), {med['wall_ratio']:.1f}x in wall (goal >= 10x)")
    args.out.write_text(json.dumps({"rows": rows, "median": med}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_main(main, "benchmarks/pc_skeletor_lbc.py")
