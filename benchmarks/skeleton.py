"""Accurate skeleton against synthetic ground truth: bifurcations (deg ≥ 3 and Σ(deg − 2)), height, time.

    python benchmarks/skeleton.py [WORLD ...] [--config configs/traits/skeleton/accurate.yaml] [--set key=value]
                                  [--fit plotw:summer plotw:winter:s01] [--out /tmp/skeleton_bench.json]
    python benchmarks/skeleton.py [WORLD ...] --change [--set cover_spacings=2.5]
    python benchmarks/skeleton.py --change-nerf RUN [RUN ...] [--views] [--set noise_factor=1.5]

``--change``: each sapling's summer → late-summer pair of truth clouds (one first-order branch broken off
between them) through the traits (``configs/traits.yaml``) and ``detect_change`` (``configs/change.yaml``);
the truth break is the summer graph's nodes missing from the late-summer graph. A lost part counts as the
broken branch when its centroid lies within 5 cm of those nodes; its base and its wood break point are compared
with the truth break point.
Each pair prints how much of the broken branch's summer wood (and of the rest) the late-summer cloud
covers (within ``cover_spacings`` x its spacing), what ``detect_change`` decides on. No-change control: the
summer cloud split into two random halves (independent samples of one surface), compared both ways, must
report no lost part.

Junctions: each skeleton bifurcation (a ``join_voxels`` group, at its mean position) is matched to the truth
graph's degree ≥ 3 nodes within 4 cm: ``split`` counts groups beyond the first on one truth node, ``false``
groups with no truth node near, ``missed`` truth nodes with no group near; ``bridge`` counts skeleton edges
joining two truth branches (:func:`bridges`). ``--plots DIR``: per cloud a PNG of
the skeleton, the truth graph and both sets of junctions. ``spur_leaf_share`` needs a leaf mask: the traits
stage's wood model (``configs/traits.yaml`` ``traits.leaf``) gives it, timed with the skeleton.

Topology structure (issue 8; all 22 clouds, mean |deg3 err|, split/false/missed; before 11.3 %, 99/316/320):
the false and missed junctions of the leafy clouds are mostly one junction displaced (a false one lies a median
5.6 cm from a truth junction, a missed one 5.5 cm from a skeleton junction) because the contracted leaf envelope
pulls the nodes off the wood (median 2.1 cm, 90 % 4.3 cm from the truth axes; 301 of the 397 terminal twigs of
those clouds follow no truth branch within 3 cm). Connectivity surgery (Cao §5: edges only between nodes whose
input points are neighbours) 13.5–19.1 %, 110/324/310 at best: touching leaves and needles connect the input
too; edges through empty space dropped 20–43 % (the axis lies a radius from any input point); twigs shorter
than 0.75–2 envelope radii pruned 16.5–38 %; laterals re-hung where their axis meets the parent 10.9 %,
96/307/324. Kept: short needle-only twigs pruned on clouds of curves (``spur_leaf_share``) 10.4 %, 98/312/320
(wood model mixed_flow_extent), 9.1 %, 96/307/323 (the default mixed_flow_extent_winter).
Wood-aware contraction (``--set wood_contraction=true``: the leafy clouds' wood points alone; figures in
``configs/traits/skeleton/accurate.yaml``): 14/22, 11.1 %, 96/143/196 with the leaf mask of the wood model
mixed_flow_extent_winter (14/22, 10.6 %, 101/134/194 with mixed_flow_extent_winter_path), 16/22, 9.3 %, 54/99/141
with the truth labels; on a second plot (seed 7) 3/18 (6/18) vs 8/18 with the model's mask: off by default.
``--leaf-model NAME``: the mask from ``configs/traits/wood/NAME.yaml``. The leaf mask's CPU is printed apart.
Conifer bridges (edges joining truth branches > 3 edge lengths + 3 cm apart along the truth graph): 20–29 per
cloud with or without surgery; two prongs 1–2 cm apart contract onto one midline (``tests/test_topology.py``).

For every truth cloud ``WORLD/ground_truth/saplings/<id>/<season>/cloud.ply`` (default worlds: the demo's
``/tmp/demo_run/world`` and the plot's ``/tmp/plotw``) the height (above the world's ground under the sapling)
and the accurate skeleton of ``configs/traits/skeleton/accurate.yaml`` are measured and set beside the truth
``traits.json``. ``--fit WORLD:SEASON`` names the clouds the config's constants were fitted on: they are
listed apart (``WORLD:SEASON:SAPLING`` names one cloud), the goal (bifurcations within ±10 %) is counted
on the others. Skeleton CPU seconds per input
point and per contracted (voxel-sampled) point are printed beside PC-Skeletor's ≈ 1.1–1.7 ms per point on 2
cores (REFERENCES.md; goal ≥ 10× faster). REFERENCES.md does not say which points its figure counts; the
contraction's cost grows with the contracted points, so per contracted point is the conservative basis. That
figure comes from another machine: ``benchmarks/pc_skeletor_lbc.py`` times PC-Skeletor's own loop beside ours here
(2026-12-14: ours 1.0–3.8× faster, median 1.5×).

The robust Laplacian's build depends on the order of the points (``point_order``), and the counts with it: before
reading a change of a few clouds as real, run the benchmark under random orders too, e.g.
``for s in 1 2 3; do python benchmarks/skeleton.py --set point_order=random order_seed=$s --out /tmp/sk_$s.json; done``
(HEAD: 13–15/22 under three random orders, 14/22 in the input order), or ``--orders 5``: the input order and
random orders 1–4 in one run, each order's count within ±10 %, each cloud's median over the orders and the spread
(2026-12-25, before the leaf-off point: 14 / 15 / 12 / 15 / 12 of 22, medians 16/22; the misses are biases, not
noise: plotw s03 summer +34 %, the conifer's late and summer clouds +35 / +25 %, s01 and s06 winter −20 / −14 %).
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import yaml  # noqa: E402
from scipy.sparse.csgraph import dijkstra  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from sapling_jax.io import read_cloud, write_figure, write_json  # noqa: E402
from sapling_jax.traits.bifurcations import bifurcation_points, match_junctions  # noqa: E402
from sapling_jax.traits.height import stem_height  # noqa: E402
from sapling_jax.traits.measure import leaf_points, skeletonize  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PC_SKELETOR_MS = (1.1, 1.7)
MATCH_M = 0.04  # a skeleton junction this close to a truth branch node is that node


def truth_clouds(worlds: list[Path]):
    for world in worlds:
        gt = world / "ground_truth"
        saplings = {s["id"]: s for s in json.loads((gt / "world.json").read_text())["saplings"]}
        for cloud in sorted(gt.glob("saplings/*/*/cloud.ply")):
            sid, season = cloud.parent.parent.name, cloud.parent.name
            yield world, sid, season, cloud, json.loads((cloud.parent / "traits.json").read_text()), saplings[sid]


def truth_junctions(graph: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truth graph nodes (N, 3), its (E, 2) edges and the indices of its degree ≥ 3 nodes."""
    xyz, edges = np.asarray(graph["nodes_xyz"], float), np.asarray(graph["edges"], np.int64)
    deg = np.bincount(edges.ravel(), minlength=len(xyz))
    return xyz, edges, np.flatnonzero(deg >= 3)


def bridges(nodes: np.ndarray, edges: np.ndarray, graph: dict, near_m: float = 0.03) -> int:
    """Skeleton edges (E, 2) between nodes (K, 3) that join two truth branches: both ends within ``near_m`` of
    truth nodes that lie more than 3 × the edge's length + ``near_m`` apart along the truth graph."""
    xyz, t_edges, _ = truth_junctions(graph)
    w = np.linalg.norm(xyz[t_edges[:, 0]] - xyz[t_edges[:, 1]], axis=1)
    g = sp.csr_matrix((np.maximum(w, 1e-9), (t_edges[:, 0], t_edges[:, 1])), shape=(len(xyz), len(xyz)))
    d, i = cKDTree(xyz).query(nodes)
    a, b = i[edges[:, 0]], i[edges[:, 1]]
    ok = (d[edges[:, 0]] < near_m) & (d[edges[:, 1]] < near_m) & (a != b)
    if not ok.any():
        return 0
    src, inv = np.unique(a[ok], return_inverse=True)
    along = dijkstra(g, directed=False, indices=src)[inv.ravel(), b[ok]]
    length = np.linalg.norm(nodes[edges[ok, 0]] - nodes[edges[ok, 1]], axis=1)
    return int((along > 3 * length + near_m).sum())


def plot_junctions(path: Path, title: str, sk, offset: np.ndarray, groups_xyz: np.ndarray, graph: dict) -> None:
    """Side views (x–z, y–z) of the skeleton (black), the truth graph (green) and their junctions."""
    xyz, edges, tj = truth_junctions(graph)
    deg = np.bincount(edges.ravel(), minlength=len(xyz))
    nodes = sk.tree.nodes + offset
    fig, axes = plt.subplots(1, 2, figsize=(12, 8))
    for ax, (a, b) in zip(axes, ((0, 2), (1, 2))):
        for p, q in edges:
            ax.plot(xyz[[p, q], a], xyz[[p, q], b], "-", c="tab:green", lw=0.6)
        for p, q in sk.tree.edges:
            ax.plot(nodes[[p, q], a], nodes[[p, q], b], "k-", lw=0.7)
        ax.scatter(xyz[tj, a], xyz[tj, b], s=18 * (deg[tj] - 2), c="tab:green", label="truth deg >= 3 (size: deg - 2)")
        ax.scatter(groups_xyz[:, a], groups_xyz[:, b], s=30, c="tab:red", marker="x", label="skeleton bifurcations")
        ax.set(aspect="equal", xlabel="xy"[a] + " (m)", ylabel="z (m)")
    axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle(title)
    write_figure(path, fig)


def children_cpu() -> float:
    """CPU seconds of this process's ended children (``tiles`` > 1: the slab workers, reaped at pool shutdown)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def measure(cloud_path: Path, sap: dict, cfg: dict, plot: Path | None = None, leaf_cfg: dict | None = None) -> dict:
    """One truth cloud; ``leaf_cfg``: the traits' ``leaf`` options, whose wood model gives the leaf mask that
    ``spur_leaf_share`` needs (timed with the skeleton)."""
    cloud = read_cloud(cloud_path)
    offset = cloud.xyz.mean(axis=0)
    xyz = cloud.xyz - offset
    h = stem_height(xyz, float(sap["position_W"][2]) - offset[2])
    leaf_cpu = [0.0]

    def leaf():
        t = time.process_time()
        mask = leaf_points(xyz, leaf_cfg, h)
        leaf_cpu[0] += time.process_time() - t
        return mask

    t_cpu, t_kids, t_wall = time.process_time(), children_cpu(), time.perf_counter()
    sk = skeletonize(xyz, cfg, height_m=h.height_m, leaf=None if leaf_cfg is None else leaf)
    cpu, wall = time.process_time() - t_cpu + children_cpu() - t_kids, time.perf_counter() - t_wall
    groups_xyz = bifurcation_points(sk.tree, sk.join_m)
    graph = json.loads((cloud_path.parent / "graph.json").read_text())
    truth_xyz, _, tj = truth_junctions(graph)
    if plot is not None:
        plot_junctions(plot, f"{cloud_path.parent.parent.name} {cloud_path.parent.name}: skeleton {len(groups_xyz)} "
                       f"bifurcations, truth {len(tj)}", sk, offset, groups_xyz + offset, graph)
    return {"n_points": len(xyz), "height_m": h.height_m, "deg3": sk.bifurcations.deg3, "sum": sk.bifurcations.sum,
            "prune_length_m": sk.prune_length_m, "n_nodes": len(sk.tree.nodes), "n_frozen": sk.contraction.n_frozen,
            "n_contracted": len(sk.contraction.points), "iterations": sk.contraction.iterations, "cpu_s": cpu,
            "leaf_cpu_s": leaf_cpu[0],
            "wall_s": wall, **vars(match_junctions(groups_xyz + offset, truth_xyz[tj], MATCH_M)),
            "bridges": bridges(sk.tree.nodes + offset, sk.tree.edges, graph)}


def traits_leaf_config(model: str | None = None) -> dict:
    """``configs/traits.yaml``'s ``traits.leaf`` (the wood model the traits stage uses, or ``configs/traits/wood/
    <model>.yaml``)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    overrides = ["cloud=none"] + ([f"traits/wood@traits.leaf.model={model}"] if model else [])
    with initialize_config_dir(str(REPO / "configs"), version_base=None):
        return OmegaConf.to_container(compose("traits", overrides=overrides).traits.leaf, resolve=True)


def print_orders(rows: list[dict]) -> None:
    """``--orders``: deg3 within ±10 % in each point order, of each cloud's median over the orders, and the spread."""
    d = np.array([r["orders_deg3"] for r in rows], float)
    t = np.array([r["truth_deg3"] for r in rows], float)[:, None]
    ok = np.abs(d - t) <= 0.1 * t
    med = np.median(d, axis=1, keepdims=True)
    spread = (d.max(axis=1) - d.min(axis=1)) / t[:, 0]
    print(f"point orders (input, random 1..{d.shape[1] - 1}): deg3 within ±10 % "
          f"{' / '.join(str(int(c)) for c in ok.sum(axis=0))} of {len(rows)}; each cloud's median over the orders "
          f"{int((np.abs(med - t) <= 0.1 * t).sum())}/{len(rows)} (mean |err| {100 * np.mean(np.abs(med - t) / t):.1f} "
          f"%); spread (max - min) / truth median {100 * np.median(spread):.0f} %, max {100 * spread.max():.0f} %")
    for r, row in zip(rows, d):
        if np.ptp(row) > 0.1 * r["truth_deg3"]:
            print(f"  {r['world']} {r['sapling']} {r['season']}: {', '.join(str(int(x)) for x in row)} of "
                  f"{r['truth_deg3']}")


def change(worlds: list[Path], overrides: list[str]) -> None:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from sapling_jax.traits.change import ChangeParams, SessionTraits, detect_change
    from sapling_jax.traits.measure import measure_traits

    with initialize_config_dir(str(REPO / "configs"), version_base=None):
        tcfg = OmegaConf.to_container(compose("traits", overrides=["cloud=none"]).traits, resolve=True)
        ccfg = OmegaConf.to_container(compose("change", overrides=["before=none", "after=none", *overrides]).change)
    pairs: dict = {}
    for world, sid, season, path, truth, sap in truth_clouds(worlds):
        pairs.setdefault((world, sid), {})[season] = (path, truth, sap)
    found, control, errors, break_errors, false_lost, false_new = 0, 0, [], [], 0, 0
    params = ChangeParams(**ccfg)
    for (world, sid), by_season in pairs.items():
        if not {"summer", "late_summer"} <= set(by_season):
            continue
        clouds, traits, graphs = [], [], []
        for season in ("summer", "late_summer"):
            path, truth, sap = by_season[season]
            cloud = read_cloud(path)
            clouds.append(cloud)
            t = time.process_time()
            traits.append(measure_traits(cloud, {**tcfg, "ground_z": float(sap["position_W"][2])}, name=season))
            graphs.append(json.loads((path.parent / "graph.json").read_text()))
            print(f"  {world.name} {sid} {season}: traits in {time.process_time() - t:.1f} s CPU", flush=True)
        summer, late = (np.asarray(g["nodes_xyz"]) for g in graphs)
        d, _ = cKDTree(late).query(summer)
        lost = d > 1e-6  # summer graph nodes missing from late summer: the broken branch
        gone = summer[lost]
        d_stub, i_stub = cKDTree(late).query(gone)
        break_xyz = late[i_stub[np.argmin(d_stub)]]
        edges = np.asarray(graphs[0]["edges"])
        cut = edges[lost[edges[:, 1]]]
        truth_len = float(np.linalg.norm(summer[cut[:, 1]] - summer[cut[:, 0]], axis=1).sum())
        t = time.process_time()
        ch = detect_change(clouds[0].xyz, traits[0], clouds[1].xyz, traits[1], params,
                           clouds[0].labels, clouds[1].labels)
        t = time.process_time() - t
        near = [float(np.min(np.linalg.norm(gone - b.centroid_xyz, axis=1))) for b in ch.lost]
        hit = [b for b, n in zip(ch.lost, near) if n < 0.05]
        found += bool(hit)
        false_lost += len(ch.lost) - len(hit)
        false_new += len(ch.new)  # nothing grew between summer and late summer
        if hit:
            errors.append(float(np.linalg.norm(hit[0].base_xyz - break_xyz)))
            break_errors.append(float(np.linalg.norm(hit[0].break_xyz - break_xyz)))
        # why a branch is missed: the late-summer cloud near the lost truth nodes, and how much of the lost
        # branch's summer wood (the traits' split) it covers
        wood = SessionTraits.from_traits(traits[0]).wood_points(clouds[0].xyz)
        on_lost = cKDTree(gone).query(wood)[0] < cKDTree(late).query(wood)[0]
        eps = params.cover_spacings * np.median(cKDTree(clouds[1].xyz).query(clouds[1].xyz, k=2)[0][:, 1])
        covered = cKDTree(clouds[1].xyz).query(wood)[0] <= eps
        where = (f"base {100 * errors[-1]:.1f} cm, wood break point {100 * break_errors[-1]:.1f} cm from the break, "
                 f"length {hit[0].length_m:.2f} m (truth {truth_len:.2f} m); {len(hit)} lost parts on it, "
                 f"{sum(b.length_m for b in hit):.2f} m together") if hit else (
            f"truth {truth_len:.2f} m; the late-summer cloud comes within median "
            f"{100 * np.median(cKDTree(clouds[1].xyz).query(gone)[0]):.1f} cm of its {len(gone)} nodes")
        print(f"{world.name:10s} {sid}: {len(ch.lost)} lost ({len(ch.lost) - len(hit)} off the broken branch), "
              f"{len(ch.new)} new parts (off the sapling: {len(ch.lost_off_sapling)} lost, {len(ch.new_off_sapling)} "
              f"new); broken branch {'DETECTED' if hit else 'MISSED'}: {where}; late summer covers "
              f"{100 * covered[on_lost].mean():.0f} % of its summer wood, {100 * covered[~on_lost].mean():.0f} % of "
              f"the rest; change {t:.1f} s CPU", flush=True)
        half = np.random.default_rng(0).random(len(clouds[0])) < 0.5
        a, b = clouds[0].select(half), clouds[0].select(~half)
        ta, tb = (measure_traits(c, {**tcfg, "ground_z": float(by_season["summer"][2]["position_W"][2])}, name=n)
                  for c, n in ((a, "summer-a"), (b, "summer-b")))
        same = [detect_change(x.xyz, tx, y.xyz, ty, params, x.labels, y.labels) for x, tx, y, ty in
                ((a, ta, b, tb), (b, tb, a, ta))]
        n_same, n_grew = sum(len(c.lost) for c in same), sum(len(c.new) for c in same)
        control += n_same == 0
        print(f"{'':10s} {sid}: no-change control (summer halves, both ways): {n_same} lost parts "
              f"({', '.join(f'{x.length_m:.2f} m' for c in same for x in c.lost) or 'none'}), {n_grew} new", flush=True)
    n_pairs = sum({'summer', 'late_summer'} <= set(v) for v in pairs.values())
    err = (f"to the truth break: base median {100 * np.median(errors):.1f} cm, max {100 * np.max(errors):.1f} cm; "
           f"wood break point median {100 * np.median(break_errors):.1f} cm, max {100 * np.max(break_errors):.1f} cm"
           if errors else "none located")
    print(f"broken branch detected in {found}/{n_pairs} saplings ({err}); {false_lost} lost parts off the broken "
          f"branch, {false_new} new parts (none grew); no lost part in {control}/{n_pairs} no-change controls")


def change_nerf(runs: list[Path], overrides: list[str], views: bool) -> None:
    """``--change-nerf RUN``: each sapling's consecutive NeRF exports of a demo/plot run (``RUN/saplings/<id>/<session>/
    export/cloud.ply`` with the traits stage's ``traits/``) through ``detect_change`` as the pipeline runs it; the truth
    break of ``RUN/world/ground_truth`` moved into M1 with the true ``T_M1_W`` (the first session's ``T_M_W``).
    A lost part is on the break when its centroid lies within 10 cm of the truth break's nodes (NeRF skeletons
    wander). Decidability: how much of the broken branch the before cloud (and its wood) holds, and how much of it
    the after cloud still covers within the cover distance ``eps``."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from experiments.change import session
    from sapling_jax.io import read_transforms_json
    from sapling_jax.traits.change import ChangeParams, cover_distance, detect_change, pair_noise

    with initialize_config_dir(str(REPO / "configs"), version_base=None):
        ccfg = OmegaConf.to_container(compose("change", overrides=["before=none", "after=none", *overrides]).change)
    params = ChangeParams(**ccfg)
    total = {"pairs": 0, "found": 0, "false_lost": 0, "new": 0, "not_observed": 0, "off_sapling": 0,
             "break_off_sapling": 0}
    for run in runs:
        gt = run / "world" / "ground_truth"
        world = json.loads((gt / "world.json").read_text())
        T = np.asarray(world["sessions"][sorted(world["sessions"])[0]]["T_M_W"], float)
        for sap in sorted((run / "saplings").iterdir()):
            sessions = sorted(d.name for d in sap.iterdir() if (d / "export" / "cloud.ply").exists())
            graphs = [gt / "saplings" / sap.name / s / "graph.json" for s in ("summer", "late_summer")]
            if len(sessions) < 2 or not all(g.exists() for g in graphs):
                continue
            summer, late = (np.asarray(json.loads(g.read_text())["nodes_xyz"], float) for g in graphs)
            gone = summer[cKDTree(late).query(summer)[0] > 1e-6] @ T[:3, :3].T + T[:3, 3]
            for a, b in zip(sessions, sessions[1:]):
                (cb, tb, _), (ca, ta, _) = (session(sap / s / "export" / "cloud.ply", sap / s / "traits", {}, s, False)
                                            for s in (a, b))
                cams = [read_transforms_json(sap / s / "sfm" / "transforms.json", check_images=False) if views
                        else None for s in (a, b)]
                t = time.process_time()
                ch = detect_change(cb.xyz, tb, ca.xyz, ta, params, cb.labels, ca.labels, *cams)
                t = time.process_time() - t
                near = [float(np.min(np.linalg.norm(gone - x.centroid_xyz, axis=1))) for x in ch.lost]
                hit = sum(n < 0.10 for n in near)
                after_in_B = ca.transformed(ch.T_B_A).xyz
                eps = cover_distance(after_in_B, params, pair_noise(ch.d_after_to_before, ch.d_before_to_after))
                held = np.mean(cKDTree(cb.xyz).query(gone)[0] < 0.03)
                held_wood = np.mean(cKDTree(tb.wood_points(cb.xyz)).query(gone)[0] < 0.03)
                still = np.mean(cKDTree(after_in_B).query(gone)[0] <= eps)
                total["pairs"] += 1
                total["found"] += hit > 0
                total["false_lost"] += len(ch.lost) - hit
                total["new"] += len(ch.new)
                total["not_observed"] += len(ch.lost_not_observed) + len(ch.new_not_observed)
                off = [float(np.min(np.linalg.norm(gone - x.centroid_xyz, axis=1))) for x in ch.lost_off_sapling]
                total["off_sapling"] += len(off) + len(ch.new_off_sapling)
                total["break_off_sapling"] += any(n < 0.10 for n in off)
                shown = ", ".join(f"{x.length_m:.2f} m at {100 * n:.0f} cm" for x, n in zip(ch.lost, near)) or "-"
                shown_off = ", ".join(f"{x.length_m:.2f} m at {100 * n:.0f} cm"
                                      for x, n in zip(ch.lost_off_sapling, off))
                print(f"{run.parent.name}/{sap.name} {a}->{b}: {len(ch.lost)} lost ({hit} on the broken branch; "
                      f"{shown}), {len(ch.new)} new, not observed {len(ch.lost_not_observed)} lost / "
                      f"{len(ch.new_not_observed)} new, off the sapling {len(off)} lost ({shown_off or '-'}) / "
                      f"{len(ch.new_off_sapling)} new, {ch.n_new_floaters} new floaters; eps {100 * eps:.1f} cm; "
                      f"broken branch: before cloud within 3 cm of {100 * held:.0f} % of its nodes (wood "
                      f"{100 * held_wood:.0f} %), after cloud within eps of {100 * still:.0f} %; change {t:.1f} s CPU",
                      flush=True)
    print(f"NeRF pairs: broken branch found in {total['found']}/{total['pairs']}; {total['false_lost']} lost parts off "
          f"it, {total['new']} new parts (none grew), {total['not_observed']} not observed, {total['off_sapling']} off "
          f"the sapling (the broken branch among them in {total['break_off_sapling']})", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("worlds", nargs="*", type=Path, default=[Path("/tmp/demo_run/world"), Path("/tmp/plotw")])
    ap.add_argument("--config", type=Path, default=REPO / "configs/traits/skeleton/accurate.yaml")
    ap.add_argument("--set", nargs="*", default=[], help="key=value (YAML value) over the config (with --change: "
                    "over configs/change.yaml's change:)")
    ap.add_argument("--fit", nargs="*", default=["plotw:summer", "plotw:winter:s01", "plotw:winter:s03"],
                    help="WORLD-DIR-NAME:SEASON[:SAPLING] of the fit clouds")
    ap.add_argument("--out", type=Path, default=Path("/tmp/skeleton_bench.json"))
    ap.add_argument("--change", action="store_true", help="the summer -> late-summer broken-branch check")
    ap.add_argument("--change-nerf", nargs="*", type=Path, default=None, metavar="RUN",
                    help="the same check on a demo/plot run's NeRF exports (its out= folders)")
    ap.add_argument("--views", action="store_true", help="with --change-nerf: pass the sessions' cameras")
    ap.add_argument("--plots", type=Path, default=None, help="folder for per-cloud skeleton vs truth junction PNGs")
    ap.add_argument("--leaf-model", default=None, help="configs/traits/wood/<NAME>.yaml for the leaf mask "
                    "(default: the traits stage's)")
    ap.add_argument("--orders", type=int, default=1, help="measure every cloud in the input order and N - 1 random "
                    "point orders (order_seed 1..N-1): the build's order noise beside the error")
    args = ap.parse_args()
    if args.orders < 1:
        ap.error(f"--orders must be >= 1, not {args.orders}")
    if args.change:
        change(args.worlds, [f"change.{kv}" for kv in args.set])
        return
    if args.change_nerf is not None:
        change_nerf(args.change_nerf or [Path("/tmp/f18/demo_out")], [f"change.{kv}" for kv in args.set], args.views)
        return
    cfg = yaml.safe_load(args.config.read_text())
    for kv in args.set:
        k, v = kv.split("=", 1)
        cfg[k] = yaml.safe_load(v)
    fit = {tuple(f.split(":")) for f in args.fit}
    leaf_cfg = (traits_leaf_config(args.leaf_model) if cfg.get("spur_leaf_share") is not None
                or cfg.get("wood_contraction") or cfg.get("leafoff_share") is not None else None)
    rows = []
    print(f"{'world':10s} {'sapling':7s} {'season':12s} {'species':9s} {'set':4s} {'deg3':>9s} {'err':>6s} "
          f"{'sum':>9s} {'err':>6s} {'height err':>10s} {'points':>6s} {'contr':>6s} {'cpu s':>6s} {'ms/pt':>6s} "
          f"{'ms/cpt':>6s} {'split':>5s} {'false':>5s} {'miss':>5s} {'bridge':>6s}")
    for world, sid, season, path, truth, sap in truth_clouds(args.worlds):
        plot = None if args.plots is None else args.plots / f"junctions-{world.name}-{sid}-{season}.png"
        r = measure(path, sap, cfg, plot, leaf_cfg)
        row = {"world": world.name, "sapling": sid, "season": season, "species": truth["species"],
               "fit": bool({(world.name, season), (world.name, season, sid)} & fit),
               "truth_deg3": truth["bifurcations_deg3"],
               "truth_sum": truth["bifurcations_sum"], "truth_height_m": truth["height_m"], **r}
        row["deg3_err"] = (r["deg3"] - row["truth_deg3"]) / row["truth_deg3"]
        row["sum_err"] = (r["sum"] - row["truth_sum"]) / row["truth_sum"]
        row["height_err_m"] = r["height_m"] - truth["height_m"]
        row["orders_deg3"] = [r["deg3"]] + [measure(path, sap, {**cfg, "point_order": "random", "order_seed": k},
                                                    None, leaf_cfg)["deg3"] for k in range(1, args.orders)]
        rows.append(row)
        print(f"{row['world']:10s} {sid:7s} {season:12s} {row['species']:9s} {'fit' if row['fit'] else '':4s} "
              f"{r['deg3']:4d}/{row['truth_deg3']:<4d} {100 * row['deg3_err']:+5.0f}% "
              f"{r['sum']:4d}/{row['truth_sum']:<4d} "
              f"{100 * row['sum_err']:+5.0f}% {100 * row['height_err_m']:+8.1f}cm {r['n_points']:6d} "
              f"{r['n_contracted']:6d} "
              f"{r['cpu_s']:6.1f} {1e3 * r['cpu_s'] / r['n_points']:6.3f} {1e3 * r['cpu_s'] / r['n_contracted']:6.3f} "
              f"{r['split']:5d} {r['false']:5d} {r['missed']:5d} {r['bridges']:6d}", flush=True)

    def leafy(r):  # the broadleaf winter clouds are bare twigs; the conifer keeps its needles
        return not (r["season"] == "winter" and r["species"] == "broadleaf")

    print()
    groups = (("held-out leafy", lambda r: not r["fit"] and leafy(r)),
              ("held-out bare", lambda r: not r["fit"] and not leafy(r)), ("fit", lambda r: r["fit"]),
              ("conifer", lambda r: r["species"] == "conifer"), ("all leafy", leafy),
              ("bare winter", lambda r: not leafy(r)), ("all", lambda r: True))
    for name, pick in groups:
        sel = [r for r in rows if pick(r)]
        if not sel:
            continue
        d3 = np.array([r["deg3_err"] for r in sel])
        su = np.array([r["sum_err"] for r in sel])
        print(f"{name:15s} n={len(sel):2d}: deg3 within ±10 % {int((np.abs(d3) <= 0.1).sum()):2d}/{len(sel)} "
              f"(mean |err| {100 * np.abs(d3).mean():4.1f} %), sum within ±10 % {int((np.abs(su) <= 0.1).sum())}/"
              f"{len(sel)} (mean |err| {100 * np.abs(su).mean():4.1f} %); junctions split/false/missed "
              f"{sum(r['split'] for r in sel)}/{sum(r['false'] for r in sel)}/{sum(r['missed'] for r in sel)} of "
              f"{sum(r['truth_deg3'] for r in sel)} true, {sum(r['bridges'] for r in sel)} bridges")
    if args.orders > 1:
        print_orders(rows)
    h = np.array([abs(r["height_err_m"]) for r in rows])
    ms = np.array([1e3 * r["cpu_s"] / r["n_points"] for r in rows])
    print(f"height |err| max {100 * h.max():.1f} cm, mean {100 * h.mean():.1f} cm (goal <= 2 cm)")
    mc = np.array([1e3 * r["cpu_s"] / r["n_contracted"] for r in rows])
    wc = np.array([1e3 * r["wall_s"] / r["n_contracted"] for r in rows])
    for kind, basis, v in (("CPU", "input", ms), ("CPU", "contracted", mc), ("wall", "contracted", wc)):
        print(f"accurate skeleton {kind} {v.min():.3f}-{v.max():.3f} ms per {basis} point (median {np.median(v):.3f}); "
              f"PC-Skeletor {PC_SKELETOR_MS[0]}-{PC_SKELETOR_MS[1]} ms per point: "
              f"{PC_SKELETOR_MS[0] / np.median(v):.1f}-{PC_SKELETOR_MS[1] / np.median(v):.1f}x faster (goal >= 10x; "
              "REFERENCES.md's machine: benchmarks/pc_skeletor_lbc.py times PC-Skeletor's loop on this one)")
    ratio = np.median([r["wall_s"] / r["cpu_s"] for r in rows])
    print(f"  median wall / CPU {ratio:.2f} (CPU: this process and its ended children, the tiles' slab workers)")
    own = np.array([r["cpu_s"] - r["leaf_cpu_s"] for r in rows])  # the traits stage computes P(wood) anyway
    n_in, n_c = (np.array([r[k] for r in rows]) for k in ("n_points", "n_contracted"))
    print(f"  of which the wood model's leaf mask {sum(r['leaf_cpu_s'] for r in rows):.1f} of "
          f"{sum(r['cpu_s'] for r in rows):.1f} s CPU; without it median {np.median(1e3 * own / n_in):.3f} ms per "
          f"input point, {np.median(1e3 * own / n_c):.3f} ms per contracted point")
    write_json(args.out, {"config": cfg, "rows": rows})
    fig, ax = plt.subplots(figsize=(7, 4))
    for r in rows:
        ax.scatter(r["truth_deg3"], r["deg3"], c="tab:green" if leafy(r) else "tab:brown",
                   marker="s" if r["fit"] else "o", zorder=3)
    lim = max(max(r["truth_deg3"] for r in rows), max(r["deg3"] for r in rows)) * 1.1
    x = np.linspace(0, lim, 2)
    ax.plot(x, x, "k-", lw=0.8)
    ax.fill_between(x, 0.9 * x, 1.1 * x, color="0.85", zorder=0)
    ax.set(xlabel="truth bifurcations (deg >= 3)", ylabel="measured", xlim=(0, lim), ylim=(0, lim),
           title="accurate skeleton: green leafy, brown bare winter, squares = fit set")
    write_figure(args.out.with_suffix(".png"), fig)
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/skeleton.py")
