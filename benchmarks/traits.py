"""Traits benchmark: speed/memory per 10⁵ and 10⁶ points, and accuracy against synthetic ground truth.

    python benchmarks/traits.py speed [--sizes 100000 1000000] [--stages accurate over segmentation]
    python benchmarks/traits.py truth [--seeds 0 1] [--density 30000]

``speed``: a synthetic 1 m sapling (``sapling_jax.synth``) sampled to N points; each stage runs in a fresh
process so its peak RSS is its own: the accurate skeleton (contraction at 8 mm, tree, pruning), the
over-skeleton contraction (1 mm, capped at ``max_points``), and the segmentation step (tip distances and
the radius sweep), the light over-skeleton of the default config and the default feature leaf rule
(features, two-stage P(wood), smoothing, leaf-off check). Peers: PC-Skeletor ≈ 1.1–1.7 ms per point on
2 cores (REFERENCES.md); goal ≥ 10× faster, segmentation ≤ 10 s per 10⁶ points. Wall and CPU seconds
are both printed (a shared machine inflates wall time).

``clouds``: labelled clouds (the synthetic world's ``ground_truth/saplings/<id>/<season>/cloud.ply`` with
its ``traits.json``, or the real palm ``pytlidar_tree_1.las`` against a geometric reference: trunk below
4.5 m = wood, fronds beyond 0.5 m of the trunk axis above 5 m = leaf, the rest ignored) measured with the
traits configs named by ``--configs`` (e.g. ``default subtree``): wood F1, LWR and bifurcations vs truth,
wall and CPU seconds of the whole traits measurement.

    python benchmarks/traits.py clouds PATH... [--configs default subtree] [--override traits.accurate.max_points=30000]

``fit``: the wood model of the ``features`` leaf rule from labelled clouds of one sapling:

    python benchmarks/traits.py fit /tmp/demo_run/world/ground_truth/saplings/s01/*/cloud.ply \\
        --out configs/traits/wood/demo_s01.yaml

``truth``: synthetic saplings with known traits (summer, late summer with a broken branch, winter):
height error (goal ≤ 2 cm), bifurcations vs truth (±10 %), wood F1 (≥ 0.8) and LWR (±25 %), the broken
branch found and located, winter LWR ≈ 0.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import time

import numpy as np

from sapling_jax.io import Cloud
from sapling_jax.synth.mesh import sample_surface
from sapling_jax.synth.sapling import SaplingSpec, grow_sapling, sapling_mesh, sapling_traits, season_variant
from sapling_jax.traits.change import detect_change
from sapling_jax.traits.measure import measure_traits, skeletonize
from sapling_jax.traits.segmentation import radius_sweep, segment_leaves, wood_scores

PC_SKELETOR_MS_PER_POINT = (1.1, 1.7)
STAGES = ("accurate", "over", "segmentation", "subtree-skeleton", "features")


def sapling_cloud(n_points: int | None, seed: int = 0, season: str = "summer", density: float | None = None):
    s0 = grow_sapling("s", SaplingSpec(height_m=1.0), np.zeros(3), np.random.default_rng(seed))
    s = season_variant(s0, season)
    mesh = sapling_mesh(s, 1, np.random.default_rng(seed + 1))
    if density is None:
        density = n_points / mesh.face_areas().sum()
    xyz, _, face = sample_surface(mesh, density, np.random.default_rng(seed + 2))
    return s0, s, xyz, mesh.labels[face], sapling_traits(s, mesh, mesh.labels[face])


def _config(name: str) -> dict:
    from pathlib import Path

    from omegaconf import OmegaConf

    return OmegaConf.to_container(OmegaConf.load(Path(__file__).resolve().parents[1] / "configs" / name))


def _stage(args) -> dict:
    stage, n = args
    _, _, xyz, _, _ = sapling_cloud(n)
    t0, c0 = time.perf_counter(), time.process_time()
    if stage == "accurate":
        sk = skeletonize(xyz, {"down_sample": 0.008, "prune_length_m": 0.03})
        contracted = len(sk.contraction.points)
    elif stage == "over":
        sk = skeletonize(xyz, {"down_sample": 0.001})
        contracted = len(sk.contraction.points)
    elif stage == "subtree-skeleton":  # the light over-skeleton of the default config (leaf-off check)
        sk = skeletonize(xyz, _config("traits/skeleton/subtree.yaml"))
        contracted = len(sk.contraction.points)
    elif stage == "features":  # the default leaf rule: features, two-stage P(wood), smoothing, leaf-off check
        from sapling_jax.traits.classifier import CONTEXT_K, cascade_probability, model_from_config, smooth
        from sapling_jax.traits.features import neighbours
        from sapling_jax.traits.height import stem_height
        from sapling_jax.traits.measure import wood_features
        from sapling_jax.traits.segmentation import segment_features

        model = _config("traits/wood/demo_s01.yaml")
        sk = skeletonize(xyz, _config("traits/skeleton/subtree.yaml"))
        height = stem_height(xyz)
        t0, c0 = time.perf_counter(), time.process_time()
        stages = [model_from_config(m) for m in model["stages"]]
        knn = neighbours(xyz, max(CONTEXT_K))
        p = smooth(cascade_probability(stages, wood_features(xyz, height, knn), xyz, knn[1]), xyz, 8, 2, knn[1])
        segment_features(xyz, p, model["threshold"], sk.tree, (sk.contraction.points, sk.contraction.contracted),
                         0.24 * height.height_m)
        contracted = 0
    else:  # segmentation step on a given over-skeleton (built outside the timing)
        t_sk = skeletonize(xyz, {"down_sample": 0.004}).tree
        t0, c0 = time.perf_counter(), time.process_time()
        lw = segment_leaves(xyz, t_sk, 0.012)
        radius_sweep(lw, [0.004, 0.008, 0.012, 0.02, 0.04, 0.08])
        contracted = 0
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"stage": stage, "n": len(xyz), "contracted": contracted, "wall_s": wall, "cpu_s": cpu,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def speed(sizes: list[int], stages: list[str]) -> None:
    print(f"{'stage':<18} {'points':>8} {'contracted':>10} {'wall s':>8} {'cpu s':>8} {'ms/pt in':>9} "
          f"{'ms/pt contr':>11} {'peak MB':>8}   peer / limit")
    ctx = mp.get_context("spawn")
    for n in sizes:
        for stage in stages:
            pool = ctx.Pool(1)
            r = pool.map(_stage, [(stage, n)])[0]
            pool.close()
            pool.join()
            per_in = 1e3 * r["cpu_s"] / r["n"]
            per_c = 1e3 * r["cpu_s"] / r["contracted"] if r["contracted"] else float("nan")
            peer = (f"PC-Skeletor {PC_SKELETOR_MS_PER_POINT[0]}-{PC_SKELETOR_MS_PER_POINT[1]} ms/pt "
                    f"(x{PC_SKELETOR_MS_PER_POINT[0] / per_c:.1f}-{PC_SKELETOR_MS_PER_POINT[1] / per_c:.1f} per "
                    f"contracted pt)" if r["contracted"] else
                    f"limit 10 s per 1e6 pts -> {r['wall_s'] * 1e6 / r['n']:.2f} s per 1e6")
            print(f"{stage:<18} {r['n']:>8} {r['contracted']:>10} {r['wall_s']:>8.2f} {r['cpu_s']:>8.2f} "
                  f"{per_in:>9.4f} {per_c:>11.4f} {r['peak_rss_mb']:>8.0f}   {peer}", flush=True)


def truth(seeds: list[int], density: float, fast: bool = False) -> None:
    cfg = {"ground_z": 0.0, "leaf": {"radius_m": 0.012}}
    if fast:  # change detection only needs the accurate skeleton
        cfg["segmentation"] = {"down_sample": 0.01}
    for seed in seeds:
        results = {}
        for season in ("summer", "late_summer", "winter"):
            s0, s, xyz, labels, gt = sapling_cloud(None, seed, season, density)
            t0 = time.perf_counter()
            tr = measure_traits(Cloud(xyz, labels=labels), cfg)
            dt = time.perf_counter() - t0
            results[season] = (s0, s, xyz, labels, gt, tr)
            sc = wood_scores(tr.leaf_wood.leaf, labels)
            c = tr.segmentation.contraction
            data_r = segment_leaves(xyz, tr.segmentation.tree, None, (c.points, c.contracted))
            sweep = radius_sweep(tr.leaf_wood, [0.012, 0.02, 0.04, 0.06, 0.08, 0.12], labels)
            best = max(sweep, key=lambda r: r["wood_f1"])
            b = tr.accurate.bifurcations.deg3
            print(f"seed {seed} {season:<11} n={len(xyz):>6} {dt:6.1f} s | height {tr.height.height_m:.4f} "
                  f"truth {gt['height_m']:.4f} err {100 * (tr.height.height_m - gt['height_m']):+.2f} cm | "
                  f"bif deg3 {b} truth {gt['bifurcations_deg3']} "
                  f"({100 * (b - gt['bifurcations_deg3']) / max(gt['bifurcations_deg3'], 1):+.0f} %) | "
                  f"LWR {tr.leaf_wood.lwr:.2f} truth {gt['lwr']:.2f}, wood F1 {sc['wood_f1']:.2f} (r 1.2 cm); "
                  f"data r {data_r.radius_m * 100:.1f} cm: F1 "
                  f"{wood_scores(data_r.leaf, labels)['wood_f1']:.2f} LWR {data_r.lwr:.2f}; best of sweep "
                  f"r {best['radius_m'] * 100:.0f} cm F1 {best['wood_f1']:.2f} LWR {best['lwr']:.2f}", flush=True)
        s0, _, xb, _, _, tb = results["summer"]
        _, s_late, xa, _, _, ta = results["late_summer"]
        ch = detect_change(xb, tb, xa, ta)
        g = s0.graph
        broken = g.xyz[g.axis == s_late.broken_axis] @ s0.T_W_local[:3, :3].T + s0.position_W
        near = [float(np.min(np.linalg.norm(broken - b.centroid_xyz, axis=1))) for b in ch.lost]
        on = [n for n in near if n < 0.05]
        print(f"seed {seed} summer->late_summer: {len(ch.lost)} lost parts, {len(on)} on the broken branch "
              f"(centroid {100 * min(near, default=np.inf):.1f} cm from its axis), {len(near) - len(on)} elsewhere; "
              f"broken branch {'DETECTED' if on else 'missed'}; KDE JS {ch.kde_js:.3f}, "
              f"dLWR {ch.deltas['delta_lwr']:+.2f}", flush=True)


def palm_reference(xyz: np.ndarray) -> np.ndarray:
    """Reference labels of the real palm by geometry (not by any trait code): 0 trunk, 1 frond, 2 ignored."""
    z = xyz[:, 2] - xyz[:, 2].min()
    axis = np.median(xyz[z < 4.5, :2], axis=0)
    off_axis = np.linalg.norm(xyz[:, :2] - axis, axis=1) > 0.5
    return np.where(z < 4.5, 0, np.where((z >= 5.0) & off_axis, 1, 2)).astype(np.int32)


def clouds(paths: list[str], configs: list[str], overrides: list[str]) -> None:
    import json
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from sapling_jax.io import read_cloud

    cfgs = {}
    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parents[1] / "configs"), version_base=None):
        for name in configs:
            c = compose("traits", overrides=["cloud=x", f"traits={name}", *overrides])
            cfgs[name] = OmegaConf.to_container(c.traits, resolve=True)
    for path in map(Path, paths):
        cloud = read_cloud(path)
        truth_file = path.parent / "traits.json"
        truth = json.loads(truth_file.read_text()) if truth_file.exists() else {}
        labels = cloud.labels if truth else palm_reference(cloud.xyz)
        cloud = Cloud(cloud.xyz, labels=labels)
        wood, leaf = int((labels == 0).sum()), int((labels == 1).sum())
        t_lwr = leaf / max(wood, 1)
        tag = "/".join(path.parts[-3:-1]) if truth else path.name
        for name, cfg in cfgs.items():
            t0, c0 = time.perf_counter(), time.process_time()
            tr = measure_traits(cloud, cfg)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            sc = wood_scores(tr.leaf_wood.leaf, labels)
            known = (labels == 0) | (labels == 1)  # the palm's ignored points count on neither side
            lwr = tr.leaf_wood.leaf[known].sum() / max((~tr.leaf_wood.leaf[known]).sum(), 1)
            b, tb = tr.accurate.bifurcations.deg3, truth.get("bifurcations_deg3")
            bs, tbs = tr.accurate.bifurcations.sum, truth.get("bifurcations_sum")
            bif = (f"bif deg3 {b} truth {tb} ({100 * (b - tb) / tb:+.0f} %) sum {bs} truth {tbs} "
                   f"({100 * (bs - tbs) / tbs:+.0f} %)" if tb else f"bif {b} (no truth)")
            if "height_m" in truth:
                bif += f" | height err {100 * (tr.height.height_m - truth['height_m']):+.1f} cm"
            lwr_err = f"{100 * (lwr - t_lwr) / t_lwr:+.0f} %" if t_lwr else "truth 0"
            print(f"{tag:<22} {name:<8} n={len(cloud):>6} | wood F1 {sc['wood_f1']:.2f} "
                  f"(P {sc['wood_precision']:.2f} R {sc['wood_recall']:.2f}) LWR {lwr:6.2f} "
                  f"truth {t_lwr:5.2f} ({lwr_err}) "
                  f"[{tr.leaf_wood.rule} {tr.leaf_wood.radius_m:.3f}] | {bif} "
                  f"prune {tr.accurate.prune_length_m * 100:.1f} cm | {wall:6.1f} s wall {cpu:6.1f} s CPU", flush=True)


def fit(paths: list[str], out: str, ridge: float, smooth_k: int, smooth_rounds: int, n_stages: int = 2) -> None:
    """Fit the wood model on the labelled clouds ``paths`` (one sapling's seasons) and write its config:
    weights by :func:`fit_cascade` (``n_stages`` stages); threshold = the smoothed P(wood) at which the
    pooled LWR of the clouds with leaves equals their true LWR (a calibration, not a search for the best F1)."""
    from pathlib import Path

    from omegaconf import OmegaConf

    from sapling_jax.io import read_cloud, write_text
    from sapling_jax.traits.classifier import cascade_probability, fit_cascade, smooth
    from sapling_jax.traits.features import feature_names
    from sapling_jax.traits.height import stem_height
    from sapling_jax.traits.measure import wood_features

    data = []
    for path in paths:
        c = read_cloud(path)
        xyz = c.xyz - c.xyz.mean(axis=0)
        data.append((wood_features(xyz, stem_height(xyz)), c.labels == 0, xyz))
    stages = fit_cascade(data, feature_names(), n_stages, ridge)
    p = np.concatenate([smooth(cascade_probability(stages, f, xyz), xyz, smooth_k, smooth_rounds)
                        for f, y, xyz in data if (~y).any()])
    y = np.concatenate([y for _, y, _ in data if (~y).any()])
    leaf_fraction = float((~y).mean())
    threshold = float(np.quantile(p, leaf_fraction))  # P(wood) <= threshold: the true number of leaf points
    tag = ", ".join(str(Path(q).parent) for q in paths)
    header = (f"# Wood model (sapling_jax.traits.classifier): fitted by `python benchmarks/traits.py fit` on {tag}\n"
              f"# (ridge {ridge:g}, {len(y)} labelled points with leaves); threshold: pooled LWR = truth there.\n")
    cfg = {"fitted_on": tag, "threshold": threshold, "smooth_k": smooth_k, "smooth_rounds": smooth_rounds,
           "stages": [m.as_dict() for m in stages]}
    write_text(out, header + OmegaConf.to_yaml(OmegaConf.create(cfg)))
    print(f"wrote {out}: threshold {threshold:.3f}, {sum(len(m.weights) for m in stages)} weights")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["speed", "truth", "clouds", "fit"])
    ap.add_argument("--out", default="configs/traits/wood/demo_s01.yaml", help="fit: the model config to write")
    ap.add_argument("--ridge", type=float, default=10.0, help="fit: ridge weight")
    ap.add_argument("paths", nargs="*", help="clouds: labelled clouds to measure")
    ap.add_argument("--configs", nargs="+", default=["default", "subtree"])
    ap.add_argument("--override", nargs="*", default=[], help="clouds: Hydra overrides of the traits app")
    ap.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--stages", nargs="+", default=list(STAGES), choices=list(STAGES))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--density", type=float, default=30_000.0)
    ap.add_argument("--fast", action="store_true", help="coarse over-skeleton (leaf/wood figures not valid)")
    a = ap.parse_args()
    if a.what == "speed":
        speed(a.sizes, a.stages)
    elif a.what == "clouds":
        clouds(a.paths, a.configs, a.override)
    elif a.what == "fit":
        fit(a.paths, a.out, a.ridge, 8, 2)
    else:
        truth(a.seeds, a.density, a.fast)


if __name__ == "__main__":
    main()
