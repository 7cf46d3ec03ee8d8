"""``sapling-jax <stage> key=value …``: dispatch to the Hydra app of each stage in ``experiments/``.

Each stage is an ordinary Hydra app (``python experiments/<module>.py key=value`` works the same);
this entry point only picks the module and hands it the remaining arguments, so multirun
(``-m``), ``--cfg job`` and every other Hydra flag behave as documented by Hydra.
"""

from __future__ import annotations

import importlib
import sys

# stage -> (module in experiments/, one-line description)
STAGES: dict[str, tuple[str, str]] = {
    "synth": ("synth", "write a synthetic forest plot with ground truth (preset=tiny|demo|plot)"),
    "georef": ("georef", "fit T_E_M from GNSS fixes of a session (level 3)"),
    "merge": ("merge", "merge LiDAR SLAM sessions into one pose graph in M1 (level 2)"),
    "domes": ("domes", "find the dome sub-trajectory around each sapling"),
    "sfm": ("sfm", "COLMAP on a dome + Umeyama Sim(3) into the map frame (loose coupling)"),
    "train": ("train", "train the hash-grid NeRF of one sapling"),
    "eval": ("eval", "render held-out views: PSNR / SSIM / LPIPS"),
    "export": ("export", "export the NeRF as a metric point cloud S_ij"),
    "traits": ("traits", "height, skeleton, bifurcations, leaf/wood, LWR, leaf profile of a cloud"),
    "change": ("change", "changes of one sapling between two sessions"),
    "compare": ("compare", "cloud vs reference (TLS): accuracy, completeness, F-score, traits"),
    "run": ("run_plot", "all levels for a plot: georef → merge → domes → sfm → train → … → tables"),
    "tables": ("tables", "collect runs (a sweep) into tables with mean ± std"),
    "demo": ("demo", "synthesise the demo world and run everything on it"),
    "ablation": ("ablation_coupling", "loose vs joint coupling ablation over noise and seeds"),
}


def usage() -> str:
    width = max(map(len, STAGES))
    lines = ["usage: sapling-jax <stage> [key=value ...] [hydra flags, e.g. -m for multirun]", "", "stages:"]
    lines += [f"  {name:<{width}}  {desc}" for name, (_, desc) in STAGES.items()]
    lines += ["", "Each stage writes its outputs and a *.json summary into out=DIR.",
              "sapling-jax <stage> --help shows that stage's configuration."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        raise SystemExit(0 if argv else 2)
    stage, rest = argv[0], argv[1:]
    if stage not in STAGES:
        print(f"sapling-jax: unknown stage {stage!r}\n\n{usage()}", file=sys.stderr)
        raise SystemExit(2)
    module = importlib.import_module(f"experiments.{STAGES[stage][0]}")
    sys.argv = [f"sapling-jax {stage}", *rest]
    module.main()


if __name__ == "__main__":
    main()
