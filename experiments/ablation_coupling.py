"""``sapling-jax ablation``: loose vs joint coupling over SLAM noise and seeds on the synthetic world.

One job = one (coupling, noise, seed) case (:mod:`sapling_jax.coupling.ablation`): it writes
``ablation.json`` (PSNR/SSIM/LPIPS of refined and un-refined test views, pose and Sim(3) errors vs
truth, cloud accuracy/completeness/F-score), ``cloud.ply`` (exported, map frame) and ``views.png``
(test renders beside the truth) into its folder. A multirun (``-m``) ends by collecting every job into
``ablation.{csv,md,tex}`` (mean ± std over seeds) in the sweep folder; ``collect=DIR`` rebuilds it.

    sapling-jax ablation -m coupling=loose,joint,slam_only noise=exact,realistic seed=0,1 out=runs/ablation
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from sapling_jax.coupling.ablation import NoiseLevel, evaluate_case, make_coupling, matched_config, simulate
from sapling_jax.coupling.joint import CouplingConfig
from sapling_jax.io import Cloud, InputError, read_cloud, read_transforms_json, write_cloud, write_figure, write_json
from sapling_jax.pipeline.app import stage_app, to_container
from sapling_jax.pipeline.tables import mean_std_table, write_table

log = logging.getLogger("sapling_jax.ablation")

TABLE_METRICS = ("psnr", "ssim", "lpips", "psnr_unrefined", "scale_err_pct", "rot_err_deg", "centre_mean_cm",
                 "aligned_centre_rmse_cm", "train_rot_mean_deg", "fscore@0.02", "fscore@0.01",
                 "reg_fscore@0.02", "reg_fscore@0.01", "accuracy_cm", "completeness_cm", "n_export")


def _world(cfg: DictConfig) -> Path:
    if cfg.world is not None:
        root = Path(cfg.world)
        if not (root / "ground_truth").is_dir():
            raise InputError(root, "not a synthetic world (no ground_truth/ folder)")
        return root
    root = Path(cfg.out) / "world"
    if not (root / "synth.json").is_file():
        from sapling_jax.synth.world import synthesize

        log.info("synthesising preset %s into %s", cfg.preset, root)
        synthesize(str(cfg.preset), root, int(cfg.world_seed))
    return root


def _capture(root: Path, sapling, session) -> Path:
    hits = sorted((root / "ground_truth" / "saplings").glob("*/*/transforms.json"))
    hits = [p for p in hits if (sapling is None or p.parts[-3] == str(sapling))
            and (session is None or p.parts[-2] == str(session))]
    if not hits:
        raise InputError(root / "ground_truth" / "saplings", f"no dome transforms.json for sapling={sapling} "
                                                             f"session={session}")
    return hits[0]


def run_case(cfg: DictConfig, out: Path) -> dict:
    from sapling_jax.nerf.data import holdout_split, load_images, scaled_frames
    from sapling_jax.nerf.train import train

    if str(cfg.noise) not in cfg.noise_levels:
        raise InputError(None, f"noise={cfg.noise}: expected one of {list(cfg.noise_levels)}")
    noise = NoiseLevel(**to_container(cfg.noise_levels[str(cfg.noise)]))
    ccfg = coupling_config(cfg, noise)
    root = _world(cfg)
    tpath = _capture(root, cfg.sapling, cfg.session)
    truth = read_transforms_json(tpath)
    season = truth.meta.get("season")
    cloud_path = tpath.parents[1] / str(season) / "cloud.ply" if season else None
    ref_xyz = read_cloud(cloud_path).xyz if cloud_path is not None and cloud_path.is_file() else None

    T_true = truth.T_frame_cam.copy()
    T_true[:, :3, 3] += truth.offset  # map (= world) frame
    train_idx, test_idx = holdout_split(len(truth), int(cfg.data.holdout_every))
    sim = simulate(T_true, train_idx, noise, int(cfg.seed))
    coupling = make_coupling(ccfg, sim, truth.image_paths)
    frames_train = truth.subset(train_idx).with_poses(_initial(coupling, sim, train_idx))
    log.info("%s / %s / seed %d: %d train, %d test views of %s", ccfg.mode, cfg.noise, cfg.seed,
             len(train_idx), len(test_idx), tpath)
    result = train(frames_train, cfg, out / "nerf", coupling=coupling)

    frames_test = truth.subset(test_idx)
    images_test = load_images(frames_test, int(cfg.data.downscale), bool(cfg.data.white_background))
    metrics, renders = evaluate_case(result, coupling, sim, scaled_frames(frames_test, int(cfg.data.downscale)),
                                     test_idx, train_idx, images_test, ref_xyz, cfg.eval,
                                     scaled_frames(frames_train, int(cfg.data.downscale)))
    cloud_xyz = metrics.pop("cloud_xyz", None)
    if cloud_xyz is not None and len(cloud_xyz):
        write_cloud(out / "cloud.ply", Cloud(cloud_xyz))
    _plot_views(out / "views.png", renders, images_test, metrics)
    summary = {"coupling": ccfg.mode, "noise": str(cfg.noise), "seed": int(cfg.seed), "capture": str(tpath),
               "n_train": len(train_idx), "n_test": len(test_idx), "noise_level": noise.__dict__,
               "train_seconds": result.seconds, "steps": result.steps, **metrics,
               "row": table_row(ccfg.mode, str(cfg.noise), int(cfg.seed), metrics),
               "config": {"coupling": ccfg.as_dict(), "train": to_container(cfg.train), "eval": to_container(cfg.eval)}}
    write_json(out / "ablation.json", summary)
    return summary


def coupling_config(cfg: DictConfig, noise: NoiseLevel) -> CouplingConfig:
    """The job's coupling config; ``match_noise_model=true`` sets its σ's to the simulated noise."""
    ccfg = CouplingConfig.from_dict(to_container(cfg.coupling))
    return matched_config(ccfg, noise) if bool(cfg.get("match_noise_model", False)) else ccfg


def _initial(coupling, sim, idx):
    from sapling_jax.coupling.ablation import initial_poses

    return initial_poses(coupling, sim, idx)


def table_row(mode: str, noise: str, seed: int, m: dict) -> dict:
    """The flat per-job record the table aggregates (errors in %, cm and degrees)."""
    s3, tp, cl, rc = m.get("sim3", {}), m.get("train_pose", {}), m.get("cloud", {}), m.get("registration_cloud", {})
    row = {"coupling": mode, "noise": noise, "seed": seed, "psnr": m["test"]["psnr"], "ssim": m["test"]["ssim"],
           "lpips": m["test"]["lpips"], "psnr_unrefined": m["test_unrefined"]["psnr"],
           "scale_err_pct": 100 * abs(s3.get("scale_err", float("nan"))),
           "rot_err_deg": s3.get("rot_err_deg"), "centre_mean_cm": 100 * tp.get("centre_mean_m", float("nan")),
           "aligned_centre_rmse_cm": 100 * tp.get("aligned_centre_rmse_m", float("nan")),
           "train_rot_mean_deg": tp.get("rot_mean_deg"), "fscore@0.02": cl.get("fscore@0.02"),
           "fscore@0.01": cl.get("fscore@0.01"),
           "reg_fscore@0.02": rc.get("fscore@0.02"), "reg_fscore@0.01": rc.get("fscore@0.01"),
           "n_export": m.get("n_export"),
           "accuracy_cm": 100 * cl["accuracy_m"] if "accuracy_m" in cl else None,
           "completeness_cm": 100 * cl["completeness_m"] if "completeness_m" in cl else None}
    return row


def _plot_views(path: Path, renders, truth, metrics: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(renders)
    if n == 0:
        return
    fig, ax = plt.subplots(2, n, figsize=(2.2 * n, 4.2), squeeze=False)
    for k in range(n):
        ax[0, k].imshow(truth[k])
        ax[1, k].imshow(renders[k])
        ax[1, k].set_title(f"{metrics['test']['per_image']['psnr'][k]:.1f} dB", fontsize=8)
        for a in ax[:, k]:
            a.axis("off")
    ax[0, 0].set_title("truth", fontsize=8, loc="left")
    fig.suptitle(f"held-out views after frozen-field pose refinement: PSNR {metrics['test']['psnr']:.2f} dB")
    fig.tight_layout()
    write_figure(path, fig, dpi=100)


def collect(sweep: Path) -> list[Path]:
    """Every ``ablation.json`` below ``sweep`` → ``ablation.{csv,md,tex}`` grouped by noise × coupling."""
    rows = []
    for p in sorted(Path(sweep).rglob("ablation.json")):
        rows.append(json.loads(p.read_text())["row"])
    if not rows:
        raise InputError(sweep, "no ablation.json below it to collect")
    table = mean_std_table(rows, ["noise", "coupling"], list(TABLE_METRICS),
                           caption="Loose vs joint coupling (synthetic world; mean ± std over seeds). PSNR/SSIM/"
                                   "LPIPS(alex) on held-out views after frozen-field test-pose refinement "
                                   "(psnr_unrefined: before it); Sim(3) and camera errors vs truth of the training "
                                   "cameras; fscore@0.02/0.01: exported NeRF cloud vs the true surface in M, no "
                                   "re-alignment ('–' when the export is empty); reg_fscore: the true surface moved "
                                   "by the cameras' Sim(3) frame error, vs itself (the coupling's effect alone).")
    write_json(Path(sweep) / "ablation_rows.json", rows)
    paths = write_table(table, Path(sweep) / "ablation")
    _plot_rows(Path(sweep) / "ablation.png", rows)
    return paths


PLOT_METRICS = (("psnr", "held-out PSNR (dB)"), ("fscore@0.02", "F-score @ 2 cm"),
                ("scale_err_pct", "|scale error| (%)"), ("centre_mean_cm", "camera centre error (cm)"),
                ("aligned_centre_rmse_cm", "centre RMSE after Sim(3) (cm)"),
                ("train_rot_mean_deg", "camera rotation error (°)"))


def _plot_rows(path: Path, rows: list[dict]) -> None:
    """Bars of the mean (± std over seeds) per noise level, one bar per coupling, for the headline metrics."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    noises = sorted({r["noise"] for r in rows})
    modes = [m for m in ("loose", "joint", "slam_only") if any(r["coupling"] == m for r in rows)]
    ncol = (len(PLOT_METRICS) + 1) // 2
    fig, axes = plt.subplots(2, ncol, figsize=(3.2 * ncol, 5.6))
    axes = axes.ravel()
    width = 0.8 / max(len(modes), 1)
    for ax, (key, label) in zip(axes, PLOT_METRICS, strict=False):
        ends = []
        for j, mode in enumerate(modes):
            vals = [[r[key] for r in rows if r["noise"] == n and r["coupling"] == mode and r.get(key) is not None]
                    for n in noises]
            mean = np.array([np.mean(v) if v else np.nan for v in vals])
            std = np.array([np.std(v, ddof=1) if len(v) > 1 else 0.0 for v in vals])  # as the table's
            ax.bar(np.arange(len(noises)) + j * width, mean, width, yerr=std, label=mode)
            ends += [mean - std, mean + std]
        ends = np.concatenate(ends)
        if not np.isfinite(ends).any():
            ax.text(0.5, 0.5, "no values\n(e.g. empty density export)", ha="center", va="center",
                    transform=ax.transAxes, fontsize=8)
        elif key == "psnr":  # differences of tenths of a dB: zoom in
            lo, hi = np.nanmin(ends), np.nanmax(ends)
            ax.set_ylim(lo - 0.2 * (hi - lo) - 0.05, hi + 0.2 * (hi - lo) + 0.05)
        ax.set_xticks(np.arange(len(noises)) + width * (len(modes) - 1) / 2, noises)
        ax.set_title(label, fontsize=9)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    write_figure(path, fig, dpi=100)


class AblationTable(Callback):
    """Hydra callback: at the end of a multirun, collect the jobs' results into the sweep's table."""

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        sweep = Path(OmegaConf.select(config, "hydra.sweep.dir"))
        try:
            for p in collect(sweep):
                print(f"ablation table: {p}")
        except InputError as err:
            log.warning("no ablation table: %s", err)


def rescore(job: Path) -> dict:
    """Recompute the registration-only cloud metrics of a finished job from its checkpoint's pose
    parameters (the inputs are re-simulated from the job's own config: same noise draw)."""
    from sapling_jax.coupling.evaluate import registration_cloud_metrics
    from sapling_jax.nerf.data import holdout_split
    from sapling_jax.nerf.trained import load_trained

    cfg = OmegaConf.load(job / ".hydra" / "config.yaml")
    summary = json.loads((job / "ablation.json").read_text())
    tpath = Path(summary["capture"])
    truth = read_transforms_json(tpath)
    ref_xyz = read_cloud(tpath.parents[1] / str(truth.meta["season"]) / "cloud.ply").xyz
    T_true = truth.T_frame_cam.copy()
    T_true[:, :3, 3] += truth.offset
    train_idx, _ = holdout_split(len(truth), int(cfg.data.holdout_every))
    noise = NoiseLevel(**to_container(cfg.noise_levels[str(cfg.noise)]))
    sim = simulate(T_true, train_idx, noise, int(cfg.seed))
    coupling = make_coupling(coupling_config(cfg, noise), sim, truth.image_paths)
    coupling.init(truth.subset(train_idx).with_poses(_initial(coupling, sim, train_idx)))
    trained = load_trained(job / "nerf")
    pp = {"sim3": {k: np.asarray(v) for k, v in trained.pose_params["sim3"].items()},
          "delta": np.asarray(trained.pose_params["delta"])}
    summary["registration_cloud"] = registration_cloud_metrics(coupling.T_M_cam(pp), T_true[train_idx], ref_xyz,
                                                               tuple(cfg.eval.thresholds))
    summary["row"] = table_row(summary["coupling"], summary["noise"], summary["seed"], summary)
    write_json(job / "ablation.json", summary)
    return summary["registration_cloud"]


@stage_app("ablation_coupling")
def main(cfg: DictConfig, out: Path) -> dict:
    if cfg.get("rescore") is not None:
        return {str(p.parent): rescore(p.parent) for p in sorted(Path(cfg.rescore).rglob("ablation.json"))}
    if cfg.collect is not None:
        return {"tables": [str(p) for p in collect(Path(cfg.collect))]}
    return run_case(cfg, out)


if __name__ == "__main__":
    main()
