"""Traits benchmark: speed/memory per 10⁵ and 10⁶ points, and accuracy against synthetic ground truth.

    python benchmarks/traits.py speed [--sizes 100000 1000000] [--stages accurate over segmentation]
                                      [--set laplacian=robust n_neighbors=30]
    python benchmarks/traits.py truth [--seeds 0 1] [--density 30000]

``speed``: a synthetic 1 m sapling (``sapling_jax.synth``) sampled to N points; each stage runs in a fresh
process so its peak RSS is its own: the accurate skeleton (``configs/traits/skeleton/accurate.yaml``, its
options overridden by ``--set key=value``, pruning 3 cm: contraction at 8 mm, tree, pruning), the
over-skeleton contraction (1 mm, capped at ``max_points``), and the segmentation step (tip distances and
the radius sweep), the light over-skeleton of the default config, the raw-point feature leaf rule
(features, two-stage P(wood), smoothing, leaf-off check) and the voxel rule ``leafwood``. Peers:
PC-Skeletor ≈ 1.1–1.7 ms per point on 2 cores (REFERENCES.md); goal ≥ 10× faster, segmentation ≤ 10 s
per 10⁶ points. Wall and CPU seconds are both printed (a shared machine inflates wall time).

``clouds``: labelled clouds (the synthetic world's ``ground_truth/saplings/<id>/<season>/cloud.ply`` with
its ``traits.json``, or the real palm ``pytlidar_tree_1.las`` against a geometric reference: trunk below
4.5 m = wood, fronds beyond 0.5 m of the trunk axis above 5 m = leaf, the rest ignored) measured with the
traits configs named by ``--configs`` (e.g. ``default subtree``): wood F1, LWR and bifurcations vs truth,
wall and CPU seconds of the whole traits measurement.

    python benchmarks/traits.py clouds PATH... [--configs default subtree] [--override traits.accurate.max_points=30000]

``fit``: the source-invariant voxel wood model (``traits.leafwood``) from ``--n-saplings`` generated saplings
(``generated_clouds``: seeded, disjoint from every world sapling; truth clouds as sampled, noised and thinned,
TLS scans); every demo and plot sapling is held out:

    python benchmarks/traits.py fit [--out configs/traits/wood/mixed_flow_extent.yaml] [--flow] [--n-saplings 48]
        [--seasons summer late_summer winter] [--threshold-rule expected] [--smooth-k 1 --smooth-rounds 0]
        [--path-context] [--gap-closing 0.8 0.16] [--sources truth tls] [--tls-every 2]

``leafwood``: that model per sapling × season × source (truth, TLS column, NeRF export): wood precision /
recall / F1, LWR vs truth, seconds; JSON and PNG into ``--out``:

    python benchmarks/traits.py leafwood [--model configs/traits/wood/mixed_flow_extent_winter_path.yaml] [--out DIR]
        [--no-leaf-off] [--subtree]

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
STAGES = ("accurate", "over", "segmentation", "subtree-skeleton", "features", "leafwood")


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


def _time_calls(module, names: tuple[str, ...]) -> dict:
    """CPU seconds spent in the functions ``names`` of ``module`` from now on (this process only: each stage
    runs in a fresh one); ``contract`` looks both up at call time."""
    spent = dict.fromkeys(names, 0.0)
    for name in names:
        def timed(*a, _f=getattr(module, name), _name=name, **k):
            t = time.process_time()
            try:
                return _f(*a, **k)
            finally:
                spent[_name] += time.process_time() - t
        setattr(module, name, timed)
    return spent


def _stage(args) -> dict:
    stage, n, wood_model, accurate = args
    _, _, xyz, _, _ = sapling_cloud(n)
    t0, c0 = time.perf_counter(), time.process_time()
    parts = {}
    if stage == "accurate":
        from sapling_jax.traits import skeleton

        spent = _time_calls(skeleton, ("laplacian_of", "_solve"))
        sk = skeletonize(xyz, {**_config("traits/skeleton/accurate.yaml"), "prune_length_m": 0.03, **accurate})
        contracted = len(sk.contraction.points)
        parts = {"build_s": spent["laplacian_of"], "solve_s": spent["_solve"], "iterations": sk.contraction.iterations}
    elif stage == "over":
        sk = skeletonize(xyz, {"down_sample": 0.001})
        contracted = len(sk.contraction.points)
    elif stage == "subtree-skeleton":  # the light over-skeleton of the default config (leaf-off check)
        sk = skeletonize(xyz, _config("traits/skeleton/subtree.yaml"))
        contracted = len(sk.contraction.points)
    elif stage == "features":  # the raw-point feature rule (demo_s01 model): features, P(wood), smoothing, leaf-off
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
    elif stage == "leafwood":  # the voxel rule (--model): ground, voxel pyramid (+ flow) features, MLP, leaf-off check
        from sapling_jax.traits.height import stem_height
        from sapling_jax.traits.leafwood import segment_voxel_features, voxel_model_from_config

        sk = skeletonize(xyz, _config("traits/skeleton/subtree.yaml"))
        height = stem_height(xyz)
        t0, c0 = time.perf_counter(), time.process_time()
        model = voxel_model_from_config(_config(f"traits/wood/{wood_model}.yaml"))
        segment_voxel_features(xyz, model, float(xyz[height.inliers, 2].min()), height.top_z, sk.tree,
                               (sk.contraction.points, sk.contraction.contracted))
        contracted = 0
    else:  # segmentation step on a given over-skeleton (built outside the timing)
        t_sk = skeletonize(xyz, {"down_sample": 0.004}).tree
        t0, c0 = time.perf_counter(), time.process_time()
        lw = segment_leaves(xyz, t_sk, 0.012)
        radius_sweep(lw, [0.004, 0.008, 0.012, 0.02, 0.04, 0.08])
        contracted = 0
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"stage": stage, "n": len(xyz), "contracted": contracted, "wall_s": wall, "cpu_s": cpu,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, **parts}


def speed(sizes: list[int], stages: list[str], wood_model: str = "mixed_flow_extent_winter",
          accurate: dict | None = None) -> None:
    """Each stage in a fresh process; ``accurate``: options over ``accurate.yaml`` for the accurate skeleton."""
    cfg = {**_config("traits/skeleton/accurate.yaml"), **(accurate or {})}
    print(f"accurate skeleton: laplacian {cfg.get('laplacian', 'robust')}, n_neighbors {cfg['n_neighbors']}")
    print(f"{'stage':<18} {'points':>8} {'contracted':>10} {'wall s':>8} {'cpu s':>8} {'ms/pt in':>9} "
          f"{'ms/pt contr':>11} {'peak MB':>8}   peer / limit")
    ctx = mp.get_context("spawn")
    for n in sizes:
        for stage in stages:
            pool = ctx.Pool(1)
            r = pool.map(_stage, [(stage, n, wood_model, accurate or {})])[0]
            pool.close()
            pool.join()
            per_in = 1e3 * r["cpu_s"] / r["n"]
            per_c = 1e3 * r["cpu_s"] / r["contracted"] if r["contracted"] else float("nan")
            peer = (f"PC-Skeletor {PC_SKELETOR_MS_PER_POINT[0]}-{PC_SKELETOR_MS_PER_POINT[1]} ms/pt "
                    f"(x{PC_SKELETOR_MS_PER_POINT[0] / per_c:.1f}-{PC_SKELETOR_MS_PER_POINT[1] / per_c:.1f} per "
                    f"contracted pt)" if r["contracted"] else
                    f"limit 10 s per 1e6 pts (2 cores) -> {r['wall_s'] * 1e6 / r['n']:.2f} s wall, "
                    f"{r['cpu_s'] * 1e6 / r['n']:.2f} s CPU per 1e6")
            print(f"{stage:<18} {r['n']:>8} {r['contracted']:>10} {r['wall_s']:>8.2f} {r['cpu_s']:>8.2f} "
                  f"{per_in:>9.4f} {per_c:>11.4f} {r['peak_rss_mb']:>8.0f}   {peer}", flush=True)
            if "build_s" in r:  # where the contraction's CPU goes: one L^t, M^t build and one solve per step
                print(f"{'':<18} {r['iterations']} steps; Laplacian builds {r['build_s']:.2f} s CPU "
                      f"({100 * r['build_s'] / r['cpu_s']:.0f} %), solves {r['solve_s']:.2f} s "
                      f"({100 * r['solve_s'] / r['cpu_s']:.0f} %)", flush=True)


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


WORLDS = {"demo": "/tmp/demo_run/world", "plot": "/tmp/plotw"}
NERF = "/tmp/f15/demo_out/saplings"  # NeRF exports of the demo saplings: <id>/<2026-07|2026-08>/export/cloud.ply
NERF_SEASON = {"2026-07": "summer", "2026-08": "late_summer", "2026-12": "winter"}
TLS_COLUMN = (0.8, 2.5)  # half width, height (m): the pipeline's tls_column defaults (configs/config.yaml)
AUGMENT = ((1.0, 0.0), (1.0, 0.003), (0.35, 0.005))  # truth clouds for the fit: (kept share, noise sigma m)


def labelled_clouds(worlds: dict[str, str], nerf: str | None = NERF) -> list[dict]:
    """Every cloud of the synthetic worlds: truth mesh samples per sapling × season (labels 0 wood, 1 leaf),
    the sapling's TLS scan cut to the pipeline's column about its truth centre (labels 0/1, 2 ground and
    the rest) and the demo's NeRF exports (no labels: ``truth_lwr`` is the truth cloud's of that season)."""
    from pathlib import Path

    from sapling_jax.eval.cloud_metrics import reference_column
    from sapling_jax.io import read_cloud
    from sapling_jax.traits.compare import crop

    out = []
    for world, root in worlds.items():
        gt = Path(root) / "ground_truth"
        for season_dir in sorted(gt.glob("saplings/*/*")):
            if (season_dir / "cloud.ply").exists():
                c = read_cloud(season_dir / "cloud.ply")
                out.append({"sapling": f"{world}/{season_dir.parent.name}", "season": season_dir.name,
                            "source": "truth", "xyz": c.xyz, "labels": c.labels})
        for tls in sorted(gt.glob("tls/*.las")):
            c = read_cloud(tls)
            ref = next(o for o in out if o["sapling"] == f"{world}/{tls.stem}" and o["source"] == "truth")
            col = crop(c, reference_column(c.xyz, ref["xyz"].mean(axis=0), *TLS_COLUMN))
            out.append({"sapling": f"{world}/{tls.stem}", "season": "summer", "source": "tls", "xyz": col.xyz,
                        "labels": col.labels})
    for cloud in sorted(Path(nerf).glob("*/*/export/cloud.ply")) if nerf and "demo" in worlds else []:
        sapling, season = f"demo/{cloud.parents[2].name}", NERF_SEASON.get(cloud.parents[1].name, "?")
        ref = next((o for o in out if o["sapling"] == sapling and o["season"] == season and o["source"] == "truth"),
                   None)
        out.append({"sapling": sapling, "season": season, "source": "nerf", "xyz": read_cloud(cloud).xyz,
                    "labels": None, "truth_lwr": None if ref is None else lwr_of(ref["labels"])})
    return out


FIT_SEED = 2026  # generated fit saplings grow from stream(FIT_SEED, "fit-sapling", i): no world sapling's stream
FIT_N = 48
GEN_DENSITY = 20_000.0  # truth samples per m², as the worlds' cloud_density_per_m2
GEN_TLS = {"stations": 3, "distance_m": 3.5, "height_m": 1.6, "angular_step_deg": 0.15, "footprint_rays": 7,
           "divergence_mrad": 0.3, "exit_diameter_m": 0.0035, "range_sigma_m": 0.002, "min_energy": 0.3,
           "max_range_m": 30.0}  # the demo world's TLS (configs/synth/demo.yaml)


def generated_spec(i: int, seed: int = FIT_SEED):
    """(SaplingSpec, rng) of generated sapling ``i``: every third a conifer, heights stratified over 0.4–2.5 m
    (golden-ratio sequence), stem radius, branch angle, leaf size and branching order drawn."""
    from sapling_jax.synth.seeding import stream

    rng = stream(seed, "fit-sapling", i)
    h = 0.4 + 2.1 * ((0.5 + i * 0.6180339887) % 1.0)
    spec = SaplingSpec(height_m=h, species="conifer" if i % 3 == 2 else "broadleaf",
                       stem_radius_m=0.015 * (h / 1.2) ** 0.3 * rng.uniform(0.75, 1.3),
                       max_order=int(rng.choice([2, 2, 3])) if h > 1.0 else 2,
                       branch_angle_deg=rng.uniform(35, 65), leaf_length_m=rng.uniform(0.045, 0.08))
    return spec, rng


def generated_clouds(n: int = FIT_N, seed: int = FIT_SEED, seasons=("summer", "late_summer"),
                     tls_every: int = 2, first: int = 0) -> list[dict]:
    """Labelled clouds of ``n`` generated saplings standing on the plane ``z = 0`` (:func:`generated_spec`):
    truth mesh samples per season at ``GEN_DENSITY`` (the buried base cut), and for every ``tls_every``-th
    sapling a TLS scan of its summer state (``GEN_TLS`` stations around it, a 6 m ground square in the scene;
    labels 0 wood, 1 leaf, 2 ground) cut to the pipeline's column, as :func:`labelled_clouds` gives them."""
    from sapling_jax.eval.cloud_metrics import reference_column
    from sapling_jax.synth.lidar import tls_scan
    from sapling_jax.synth.mesh import GROUND, TriMesh, concat
    from sapling_jax.synth.scene import Scene
    from sapling_jax.synth.seeding import stream
    from sapling_jax.traits.compare import crop

    out = []
    for i in range(first, n):
        spec, rng = generated_spec(i, seed)
        s0 = grow_sapling(f"g{i:02d}", spec, np.zeros(3), rng)
        for season in seasons:
            s = season_variant(s0, season)
            mesh = sapling_mesh(s, 1, stream(seed, "fit-albedo", i, season))
            xyz, _, face = sample_surface(mesh, GEN_DENSITY, stream(seed, "fit-cloud", i, season))
            above = xyz[:, 2] >= 0.0
            out.append({"sapling": f"gen/{s0.id}", "season": season, "source": "truth", "species": spec.species,
                        "xyz": xyz[above], "labels": mesh.labels[face[above]]})
            if season != "summer" or i % tls_every:
                continue
            g = 3.0
            ground = TriMesh([[-g, -g, 0], [g, -g, 0], [g, g, 0], [-g, g, 0]], [[0, 1, 2], [0, 2, 3]], GROUND, 0,
                             (0.3, 0.25, 0.2))
            scene, t_rng = Scene(concat([mesh, ground])), stream(seed, "fit-tls", i)
            a0, h = t_rng.uniform(0, 2 * np.pi), float(spec.height_m)
            parts = []
            for j in range(GEN_TLS["stations"]):
                a = a0 + 2 * np.pi * j / GEN_TLS["stations"]
                st = np.array([GEN_TLS["distance_m"] * np.cos(a), GEN_TLS["distance_m"] * np.sin(a),
                               GEN_TLS["height_m"]])
                p, lab, _, _ = tls_scan(scene, st, np.zeros(3), 0.6 * max(h, 0.5), h, GEN_TLS, t_rng)
                parts.append(Cloud(p, labels=lab))
            tls = Cloud(np.concatenate([c.xyz for c in parts]), labels=np.concatenate([c.labels for c in parts]))
            col = crop(tls, reference_column(tls.xyz, np.zeros(2), *TLS_COLUMN))
            out.append({"sapling": f"gen/{s0.id}", "season": season, "source": "tls", "species": spec.species,
                        "xyz": col.xyz, "labels": col.labels})
    return out


def lwr_of(labels: np.ndarray) -> float:
    return float((labels == 1).sum() / max((labels == 0).sum(), 1))


def voxel_training_set(xyz: np.ndarray, labels: np.ndarray, levels_m, ground: dict, extent: bool = False,
                       flow: bool = False):
    """(features, is_wood, centroids, weight) of one cloud's voxels, the labels of its non-ground points,
    their voxel index and the voxels' path forest (``features.path_forest``): a voxel's label is the majority of
    its wood/leaf points; voxels with none (ground, unlabelled) weigh 0; each cloud's labelled voxels weigh 1
    in all."""
    from sapling_jax.traits.classifier import CONTEXT_K
    from sapling_jax.traits.features import neighbours, path_forest
    from sapling_jax.traits.height import stem_height
    from sapling_jax.traits.leafwood import ground_mask, voxel_centroids, voxel_features

    xyz = xyz - xyz.mean(axis=0)
    keep = ~ground_mask(xyz, **ground)
    c, inverse = voxel_centroids(xyz[keep], levels_m[0])
    lab = labels[keep]
    wood = np.bincount(inverse, weights=lab == 0, minlength=len(c))
    leaf = np.bincount(inverse, weights=lab == 1, minlength=len(c))
    h = stem_height(xyz)
    base = float(xyz[h.inliers, 2].min())
    weight = (wood + leaf > 0).astype(np.float64)
    knn = neighbours(c, max(CONTEXT_K))
    forest = path_forest(c, *knn, 4.0 * levels_m[0])
    f = voxel_features(c, knn, base, h.top_z, levels_m, extent=extent, flow=flow, forest=forest)
    return f, wood > leaf, c, weight / max(weight.sum(), 1.0), lab, inverse, forest


def fit(out: str, levels_m, smooth_k: int = 8, smooth_rounds: int = 2, n_stages: int = 2, seed: int = 0,
        hidden=(64, 64), l2: float = 1e-4, n_saplings: int = FIT_N, fit_seed: int = FIT_SEED,
        steps: int = 6000, extent: bool = False, flow: bool = False, seasons=("summer", "late_summer"),
        threshold_rule: str = "fixed", winter_weight: float = 1.0, sources=("truth", "tls"), tls_every: int = 2,
        gap_closing: tuple[float, float] | None = None, path_context: bool = False) -> None:
    """Fit the voxel wood model on ``n_saplings`` generated saplings (:func:`generated_clouds`: truth of each of
    ``seasons``, each cloud with one of ``AUGMENT`` in turn, a winter one weighing ``winter_weight``; TLS scans
    of every ``tls_every``-th one; only the clouds of ``sources``: ``("tls",)`` gives a TLS model) and write
    its config, with ``gap_closing`` (p_wood, length_m) where given, with ``path_context`` the later stages
    reading the previous one's P along the path forest; every world sapling stays held out.
    Threshold: the median over the fit clouds with leaves of the smoothed P(wood) at which the cloud's LWR
    equals its truth (a calibration, not a search for the best F1);
    with ``threshold_rule`` "expected" the model sets it per cloud (``leafwood.expected_leaf_threshold``) and
    the fixed one is kept as the fallback of ``threshold_rule: fixed``. Printed: the LWR errors of the rule
    on the fit clouds themselves (a calibration check, not a held-out figure)."""
    import yaml
    from tqdm import tqdm

    from sapling_jax.io import write_text
    from sapling_jax.traits.classifier import cascade_probability, fit_mlp_cascade, smooth
    from sapling_jax.traits.leafwood import VoxelWoodModel, feature_names, leaf_threshold

    ground = {"cell_m": 0.1, "band_m": 0.02, "min_cover": 0.7}
    rng = np.random.default_rng(seed)
    clouds = []
    generated = [c for c in generated_clouds(n_saplings, fit_seed, tuple(seasons), tls_every) if c["source"] in sources]
    for k, c in enumerate(generated):
        share, sigma = AUGMENT[k % len(AUGMENT)] if c["source"] == "truth" else (1.0, 0.0)
        keep = rng.random(len(c["xyz"])) < share
        clouds.append((c["xyz"][keep] + rng.normal(0, sigma, (keep.sum(), 3)), c["labels"][keep], c["source"],
                       winter_weight if c["season"] == "winter" else 1.0))
    data, points = [], []
    tls_weight = 2.0  # 2 truth clouds per sapling, a TLS scan every other one: TLS is 1/3 of the weight
    for xyz, labels, source, weight in tqdm(clouds, desc="voxel features", unit="cloud"):
        f, y, c, w, lab, inverse, forest = voxel_training_set(xyz, labels, levels_m, ground, extent, flow)
        data.append((f, y, c, w * weight * (tls_weight if source == "tls" else 1.0), forest))
        points.append((lab, inverse, source))
    stages = fit_mlp_cascade(data, feature_names(levels_m, extent=extent, flow=flow), n_stages, seed=seed,
                             hidden=tuple(hidden), l2=l2, steps=steps, path=path_context)
    thresholds, probabilities = {"truth": [], "tls": []}, []
    for (f, _, c, _, forest), (lab, inverse, source) in zip(data, points):  # = voxel_wood_probabilities, non-ground
        known = lab < 2
        raw = cascade_probability(stages, f, c, forest=forest)
        p = smooth(raw, c, smooth_k, smooth_rounds)[inverse]
        probabilities.append((p[known], raw[inverse][known], lab[known]))
        if (lab == 1).any() and (lab == 0).any():
            thresholds[source].append(float(np.quantile(p[known], np.mean(lab[known] == 1))))
    model = VoxelWoodModel(levels_m[0], stages, 0.5, smooth_k, smooth_rounds, ground, "", tuple(levels_m),
                           extent=extent, flow=flow, threshold_rule=threshold_rule)
    thresholds = {k: t for k, t in thresholds.items() if t}
    model.threshold = float(np.mean([np.median(t) for t in thresholds.values()]))  # sources weigh alike
    errors, bare = [], []
    for p, raw, lab in probabilities:
        leaf = p <= leaf_threshold(model, p, raw)
        lwr = leaf.sum() / max((~leaf).sum(), 1)
        if (lab == 1).any():
            errors.append(abs(lwr / lwr_of(lab) - 1))
        else:
            bare.append(lwr)
    errors = np.asarray(errors)
    calibration = (f"{threshold_rule} threshold on the fit clouds: leafy |LWR error| median "
                   f"{100 * np.median(errors):.0f} %, within 25 % on {np.sum(errors <= 0.25)}/{len(errors)}; bare "
                   f"clouds LWR <= {max(bare, default=0.0):.3f}")
    per_source = ", ".join(f"{k} {np.min(t):.3f}-{np.max(t):.3f} (median {np.median(t):.3f})"
                           for k, t in thresholds.items())
    tag = f"generated {n_saplings} saplings (FIT_SEED {fit_seed}; {'/'.join(seasons)})"
    header = (f"# Voxel wood model (sapling_jax.traits.leafwood): fitted by `python benchmarks/traits.py fit` on\n"
              f"# {tag}: benchmarks/traits.py generated_clouds, every third a conifer, 0.4-2.5 m,\n"
              f"# {fit_sources(sources, seasons, tls_every)};\n"
              f"# {n_stages}-stage MLP {tuple(hidden)}, {steps} Adam steps{', extent features' if extent else ''}"
              f"{', flow features' if flow else ''}{', path context' if path_context else ''}; winter clouds weigh "
              f"{winter_weight:g}; P(wood) smoothed over "
              f"{smooth_k} neighbours x {smooth_rounds};\n"
              f"# {tls_share(sources, seasons, tls_every)}threshold: mean over the {len(thresholds)} sources "
              f"of the median over their clouds of the\n"
              f"# P(wood) that gives each cloud its true LWR; threshold_rule {threshold_rule}; {calibration}.\n")
    cfg = {"fitted_on": tag, "voxel_m": levels_m[0], "levels_m": list(levels_m), "radius_factor": 4.0,
           "extent_features": extent, "flow_features": flow, "threshold": model.threshold,
           "threshold_rule": threshold_rule,
           "smooth_k": smooth_k,
           "smooth_rounds": smooth_rounds, "ground": ground, "stages": [rounded(m.as_dict()) for m in stages]}
    if gap_closing:
        cfg = {**{k: v for k, v in cfg.items() if k != "stages"},
               "gap_closing": {"p_wood": float(gap_closing[0]), "length_m": float(gap_closing[1])},
               "stages": cfg["stages"]}
    write_text(out, header + yaml.safe_dump(cfg, default_flow_style=None, sort_keys=False, width=100_000))
    n_weights = sum(w.size + b.size for m in stages for w, b in m.layers)
    print(f"wrote {out}: {len(data)} clouds, {sum(len(d[1]) for d in data)} voxels, threshold {model.threshold:.3f} "
          f"(per cloud: {per_source}), {n_weights} weights; {calibration}", flush=True)


def fit_sources(sources, seasons, tls_every: int) -> str:
    """The fit clouds in words, for a model's header."""
    parts = []
    if "truth" in sources:
        parts.append(f"{' + '.join(seasons)} truth (as sampled / noised 3 mm / 35 % + 5 mm in turn)")
    if "tls" in sources:
        parts.append(f"TLS scans of every {'other one' if tls_every == 2 else f'{tls_every}-th one'}"
                     if tls_every > 1 else "TLS scans of every one")
    return " and ".join(parts)


def tls_share(sources, seasons, tls_every: int) -> str:
    """The TLS scans' share of the fit weight in words (a scan weighs 2 truth clouds), for a model's header."""
    if "truth" not in sources:
        return ""
    if "tls" not in sources:
        return "no TLS; "
    share = 2 / tls_every / (2 / tls_every + len(seasons))
    return f"TLS weighs {share:.2f}; " if (tls_every, len(seasons)) != (2, 2) else "TLS weighs 1/3; "


def rounded(obj):
    """Floats to 7 significant digits (the MLP runs in float32) for a compact config."""
    if isinstance(obj, float):
        return float(f"{obj:.7g}")
    if isinstance(obj, dict):
        return {k: rounded(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [rounded(v) for v in obj]
    return obj


def leafwood(worlds: dict[str, str], model_path: str, out: str | None, leaf_off: bool = True,
             subtree: bool = False) -> list[dict]:
    """Per sapling × season × source: wood precision/recall/F1 and LWR of the voxel feature rule vs truth,
    the segmentation's wall/CPU seconds (the over-skeleton of the leaf-off check timed apart); with ``subtree``
    (needs ``leaf_off``: the same over-skeleton) beside it the wood F1 and LWR of ``configs/traits/subtree.yaml``'s
    terminal-subtree rule over the same points (the ground set aside)."""
    from pathlib import Path

    from omegaconf import OmegaConf

    from sapling_jax.traits.height import stem_height
    from sapling_jax.traits.leafwood import (
        leaf_threshold,
        segment_voxel_features,
        voxel_model_from_config,
        voxel_wood_probabilities,
    )
    from sapling_jax.traits.segmentation import segment_subtrees

    model = voxel_model_from_config(OmegaConf.to_container(OmegaConf.load(model_path)))
    fit_set = set(model.fitted_on.split(", "))  # world saplings an older model was fitted on
    rows = []
    print(f"{'sapling':<9} {'season':<11} {'source':<5} {'set':<4} {'points':>7} {'ground':>6} | {'P':>5} {'R':>5} "
          f"{'F1':>5} | {'LWR':>6} {'truth':>6} {'err':>6} | {'seg s':>6} {'CPU s':>6} {'skel s':>6}  rule"
          + (" | subtree F1, LWR err" if subtree else ""))
    sub_cfg = _config("traits/subtree.yaml")["leaf"] if subtree else None
    for c in labelled_clouds(worlds):
        xyz = c["xyz"] - c["xyz"].mean(axis=0)
        h = stem_height(xyz)
        base = float(xyz[h.inliers, 2].min())
        t_skel = time.perf_counter()
        if leaf_off:
            sk = skeletonize(xyz, _config("traits/skeleton/subtree.yaml"))
        t_skel = time.perf_counter() - t_skel
        t0, c0 = time.perf_counter(), time.process_time()
        if leaf_off:
            lw = segment_voxel_features(xyz, model, base, h.top_z, sk.tree,
                                        (sk.contraction.points, sk.contraction.contracted))
            leaf, other = lw.leaf, lw.other
            rule = "leaf-off" if "leaf-off" in lw.radius_method else lw.radius_method.split(";")[-2].strip()
        else:
            p, raw, other = voxel_wood_probabilities(xyz, model, base, h.top_z)
            leaf, rule = (p <= leaf_threshold(model, p, raw)) & ~other, "no leaf-off check"
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        labels = c["labels"]
        known = ~other if labels is None else (labels < 2)
        lwr = float(leaf[known].sum() / max((~leaf[known] & ~other[known]).sum(), 1))
        t_lwr = lwr_of(labels) if labels is not None else c.get("truth_lwr")
        sc = wood_scores(leaf, labels, other_pred=other) if labels is not None else {}
        err = 100 * (lwr - t_lwr) / t_lwr if t_lwr else float("nan")
        sub = {}
        if subtree and leaf_off:
            st = segment_subtrees(xyz, sk.tree, (sk.contraction.points, sk.contraction.contracted),
                                  float(sub_cfg["subtree_height_fraction"]) * h.height_m,
                                  float(sub_cfg["min_bushiness"])).leaf
            s_lwr = float(st[known & ~other].sum() / max((~st[known] & ~other[known]).sum(), 1))
            sub = {"subtree_lwr": s_lwr,
                   "subtree_lwr_err_pct": 100 * (s_lwr - t_lwr) / t_lwr if t_lwr else float("nan"),
                   "subtree_wood_f1": wood_scores(st, labels, other_pred=other)["wood_f1"] if labels is not None
                   else float("nan")}
        row = {"sapling": c["sapling"], "season": c["season"], "source": c["source"],
               "set": "fit" if c["sapling"] in fit_set else "held", "n": len(xyz), "ground": int(other.sum()),
               **sc, "lwr": lwr, "truth_lwr": t_lwr, "lwr_err_pct": err, "seg_wall_s": wall, "seg_cpu_s": cpu,
               "skeleton_s": t_skel, "rule": rule, **sub}
        rows.append(row)
        f = (f"{sc['wood_precision']:5.2f} {sc['wood_recall']:5.2f} {sc['wood_f1']:5.2f}" if sc else
             f"{'-':>5} {'-':>5} {'-':>5}")
        print(f"{c['sapling']:<9} {c['season']:<11} {c['source']:<5} {row['set']:<4} {len(xyz):>7} {row['ground']:>6} "
              f"| {f} | {lwr:6.2f} {t_lwr if t_lwr is not None else float('nan'):6.2f} {err:+5.0f}% | {wall:6.2f} "
              f"{cpu:6.2f} {t_skel:6.1f}  {rule}"
              + (f" | {sub['subtree_wood_f1']:5.2f} {sub['subtree_lwr_err_pct']:+5.0f}%" if sub else ""), flush=True)
    leafy = [r for r in rows if r["source"] == "truth" and r["truth_lwr"]]
    for source in ("truth", "tls"):
        rs = [r for r in rows if r["source"] == source and r["truth_lwr"]]
        for part in ("fit", "held"):
            q = [r for r in rs if r["set"] == part]
            if q:
                print(f"{source:<5} {part:<4}: wood F1 >= 0.8 on {sum(r['wood_f1'] >= 0.8 for r in q)}/{len(q)}, "
                      f"LWR within 25 % on {sum(abs(r['lwr_err_pct']) <= 25 for r in q)}/{len(q)} "
                      f"(F1 {min(r['wood_f1'] for r in q):.2f}-{max(r['wood_f1'] for r in q):.2f})")
    winter = [r for r in rows if r["truth_lwr"] == 0]
    lwr_off = ", ".join(f"{r['lwr']:.2f}" for r in winter)
    print(f"leaf-off (truth LWR 0): LWR {lwr_off}; "
          f"{len(leafy)} leafy truth clouds")
    if out:
        from sapling_jax.io import write_json

        Path(out).mkdir(parents=True, exist_ok=True)
        write_json(Path(out) / "leafwood.json", rows)
        plot_leafwood(rows, Path(out) / "leafwood.png")
        print(f"wrote {out}/leafwood.json, leafwood.png")
    return rows


def plot_leafwood(rows: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sapling_jax.io import atomic_path

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    for source, marker, colour in (("truth", "o", "C0"), ("tls", "s", "C1"), ("nerf", "^", "C2")):
        for part, face in (("fit", "none"), ("held", colour)):
            q = [r for r in rows if r["source"] == source and r["set"] == part and r["truth_lwr"]]
            if not q:
                continue
            kw = {"marker": marker, "edgecolors": colour, "facecolors": face, "label": f"{source} ({part})"}
            ax[0].scatter([r["truth_lwr"] for r in q], [r["lwr"] for r in q], **kw)
            if source != "nerf":
                ax[1].scatter([r["truth_lwr"] for r in q], [r["wood_f1"] for r in q], **kw)
    top = max([r["truth_lwr"] for r in rows if r["truth_lwr"]] + [1.0]) * 1.1
    x = np.array([0, top])
    ax[0].plot(x, x, "k-", lw=0.8)
    ax[0].fill_between(x, 0.75 * x, 1.25 * x, color="0.85", label="±25 %", zorder=0)
    ax[0].set(xlabel="true LWR", ylabel="estimated LWR", title="leaf/wood ratio (voxel feature rule)")
    ax[1].axhline(0.8, color="k", lw=0.8)
    ax[1].set(xlabel="true LWR", ylabel="wood F1", ylim=(0, 1), title="wood F1 (goal >= 0.8)")
    for a in ax:
        a.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def positive_int(text: str) -> int:
    """An argparse type: an integer ≥ 1 (a fit on 0 saplings or 0 steps has nothing to learn from)."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def non_negative(kind):
    """An argparse type: a ``kind`` (int or float) ≥ 0 (a negative weight or round count would fit nonsense)."""
    def parse(text: str):
        value = kind(text)
        if not value >= 0:
            raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
        return value
    return parse


def main() -> None:
    from pathlib import Path

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["speed", "truth", "clouds", "fit", "leafwood"])
    ap.add_argument("--out", default=None, help="fit: the model config to write; leafwood: folder of its JSON/PNG")
    ap.add_argument("--model", default="configs/traits/wood/mixed_flow_extent_winter_path.yaml",
                    help="leafwood: the voxel wood model; speed: its configs/traits/wood name")
    ap.add_argument("--worlds", nargs="+", default=list(WORLDS), choices=list(WORLDS), help="fit/leafwood worlds")
    ap.add_argument("--no-leaf-off", action="store_true", help="leafwood: skip the over-skeleton (faster)")
    ap.add_argument("--subtree", action="store_true", help="leafwood: the terminal-subtree rule's F1/LWR beside")
    ap.add_argument("--levels", type=float, nargs="+", default=[0.005, 0.01, 0.02, 0.04], help="fit: voxel levels (m)")
    ap.add_argument("--stages-n", type=positive_int, default=2, help="fit: stages of the auto-context cascade")
    ap.add_argument("--hidden", type=int, nargs="+", default=[64, 64], help="fit: MLP hidden layer widths")
    ap.add_argument("--l2", type=float, default=1e-4, help="fit: MLP weight decay")
    ap.add_argument("--n-saplings", type=positive_int, default=FIT_N, help="fit: generated saplings")
    ap.add_argument("--steps", type=positive_int, default=6000, help="fit: Adam steps per stage")
    ap.add_argument("--extent", action="store_true", help="fit: add the extent and axis-consistency features")
    ap.add_argument("--flow", action="store_true", help="fit: add the path-frequency and geodesic features")
    ap.add_argument("--seasons", nargs="+", default=["summer", "late_summer"],
                    choices=["summer", "late_summer", "winter"], help="fit: seasons of the generated truth clouds")
    ap.add_argument("--winter-weight", type=non_negative(float), default=1.0,
                    help="fit: weight of a winter cloud (a leafy one: 1)")
    ap.add_argument("--smooth-k", type=positive_int, default=8, help="fit: P(wood) smoothing neighbours (1: none)")
    ap.add_argument("--smooth-rounds", type=non_negative(int), default=2, help="fit: P(wood) smoothing rounds")
    ap.add_argument("--sources", nargs="+", default=["truth", "tls"], choices=["truth", "tls"],
                    help="fit: the generated clouds fitted on (tls: a TLS model)")
    ap.add_argument("--tls-every", type=positive_int, default=2, help="fit: a TLS scan of every n-th sapling")
    ap.add_argument("--path-context", action="store_true",
                    help="fit: the later stages read the previous P along the path forest (features.path_context)")
    ap.add_argument("--gap-closing", type=float, nargs=2, default=None, metavar=("P_WOOD", "LENGTH_M"),
                    help="fit: the model's gap closing along the path forest (leafwood.gap_closing)")
    ap.add_argument("--threshold-rule", default="fixed", choices=["fixed", "expected"],
                    help="fit: the model's leaf threshold: fixed, or per cloud from the expected leaf count")
    ap.add_argument("paths", nargs="*", help="clouds: labelled clouds to measure")
    ap.add_argument("--configs", nargs="+", default=["default", "subtree"])
    ap.add_argument("--override", nargs="*", default=[], help="clouds: Hydra overrides of the traits app")
    ap.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--stages", nargs="+", default=list(STAGES), choices=list(STAGES))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--density", type=float, default=30_000.0)
    ap.add_argument("--fast", action="store_true", help="coarse over-skeleton (leaf/wood figures not valid)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="speed: accurate skeleton options over accurate.yaml (YAML values)")
    a = ap.parse_args()
    if a.what == "speed":
        import yaml

        if any("=" not in kv for kv in a.set):
            ap.error(f"--set takes KEY=VALUE, not {[kv for kv in a.set if '=' not in kv]}")
        speed(a.sizes, a.stages, Path(a.model).stem,
              {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in a.set)})
    elif a.what == "clouds":
        clouds(a.paths, a.configs, a.override)
    elif a.what == "fit":
        fit(a.out or "configs/traits/wood/mixed_flow_extent.yaml", a.levels, n_stages=a.stages_n, hidden=a.hidden,
            l2=a.l2, n_saplings=a.n_saplings, steps=a.steps, extent=a.extent, flow=a.flow, seasons=a.seasons,
            threshold_rule=a.threshold_rule, winter_weight=a.winter_weight, smooth_k=a.smooth_k,
            smooth_rounds=a.smooth_rounds, sources=a.sources, tls_every=a.tls_every,
            gap_closing=a.gap_closing, path_context=a.path_context)
    elif a.what == "leafwood":
        leafwood({w: WORLDS[w] for w in a.worlds}, a.model, a.out, not a.no_leaf_off, a.subtree)
    else:
        truth(a.seeds, a.density, a.fast)


if __name__ == "__main__":
    from sapling_jax.io import run_main

    run_main(main, "benchmarks/traits.py")
