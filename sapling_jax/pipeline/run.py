"""``sapling-jax run plot=DIR out=DIR``: every level of the system for one plot, stage by stage.

The run chains exactly the stages a user can run by hand (``sapling-jax georef``, ``merge``,
``domes``, ``sfm``, ``train``, ``eval``, ``export``, ``traits``, ``change``, ``compare``); each is
composed from its own Hydra config, with the run's config groups (``nerf``, ``coupling``, ``sfm``,
``georef``, ``slam``, ``traits``) laid over it, so one override such as
``nerf.train.max_steps=500`` reaches every sapling. Per-stage extra overrides go in
``stage_overrides.<stage>``.

Layout of ``out``::

    map/georef/<session>/   georef.json, trajectory_E.*, georef.png      (level 3)
    map/merge/              merged_poses.csv, map.ply, merge.json          (level 2)
    map/domes/              domes.json                                     (dome windows y_ij)
    map/tls_M1/<id>/        tls.ply: the sapling's TLS scan in M1 (when the plot has one)
    map/tls_column/<id>/    tls.ply: that scan cut to the column about the sapling (tls_column)
    map/tls_traits/<id>/    traits.json …: the TLS traits, measured once per sapling for every session's compare
    saplings/<id>/<session>/{sfm,nerf,eval,export,traits,compare_tls}/     (level 1)
    saplings/<id>/change_<a>__<b>/                                         (across sessions)
    saplings.geojson, report/ (tables, plots, report.html), run.json

Every stage folder carries a ``.stage.json`` stamp with its config key (see :mod:`.cache`): a
re-run skips what is done, ``force=true`` recomputes, and a failure in one sapling is recorded in
``run.json`` without losing the others.
"""

from __future__ import annotations

import json
import logging
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from sapling_jax.io import InputError, write_json
from sapling_jax.pipeline.cache import StageOutcome, config_key, run_cached

log = logging.getLogger("sapling_jax.run")

StageFn = Callable[[DictConfig, Path], "dict | None"]

#: config groups of the run that override the same group of every stage config
SHARED_GROUPS = ("georef", "slam", "sfm", "nerf", "coupling", "traits")

#: stages that checkpoint and resume on their own (written in place, stamped last)
RESUMABLE = {"train"}


def compose_stage(name: str, overrides: list[str], run_cfg: DictConfig) -> DictConfig:
    """The config of stage ``name`` as ``sapling-jax <name> <overrides>`` would see it, plus the run's groups."""
    from hydra import compose
    from hydra.core.global_hydra import GlobalHydra

    extra = list(OmegaConf.select(run_cfg, f"stage_overrides.{name}", default=[]) or [])
    if GlobalHydra.instance().is_initialized():
        cfg = compose(config_name=name, overrides=[*overrides, *extra])
    else:
        from hydra import initialize_config_dir

        from sapling_jax.pipeline.app import CONFIG_DIR

        with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
            cfg = compose(config_name=name, overrides=[*overrides, *extra])
    OmegaConf.set_struct(cfg, False)
    # a key the stage's own overrides set inside a shared group (the pipeline's traits.ground_z) outlives the copy
    keys = [o.split("=", 1)[0].lstrip("+") for o in [*overrides, *extra] if "=" in o and not o.startswith("~")]
    kept = {k: OmegaConf.select(cfg, k) for k in keys if k.split(".", 1)[0] in SHARED_GROUPS and "." in k}
    for group in SHARED_GROUPS:
        if group in cfg and group in run_cfg:
            cfg[group] = run_cfg[group]
    for key, value in kept.items():
        OmegaConf.update(cfg, key, value, merge=False)
    return cfg


def fingerprint(paths: list[Path]) -> list:
    """Cheap identity of input files (size, mtime) so a changed input invalidates its stage."""
    out = []
    for p in paths:
        try:
            st = p.stat()
            out.append([str(p), st.st_size, st.st_mtime_ns])
        except OSError:
            out.append([str(p), None, None])
    return out


@dataclass
class PlotRun:
    """State of one plot run: config, output root, the stage functions and what happened."""

    cfg: DictConfig
    out: Path
    stages: dict[str, StageFn]
    outcomes: list[StageOutcome] = field(default_factory=list)
    failures: list[dict] = field(default_factory=list)

    @property
    def force(self) -> bool:
        return bool(self.cfg.get("force", False))

    def stage(self, name: str, folder: Path, overrides: list[str], upstream: list[str] = (),
              inputs: list[Path] = ()) -> StageOutcome:
        """Run stage ``name`` into ``folder`` (or reuse it); raises on failure."""
        base = compose_stage(name, [*overrides, f"out={folder}"], self.cfg)
        keyed = OmegaConf.to_container(base, resolve=True)
        keyed.pop("out", None)
        key = config_key({"stage": name, "cfg": keyed, "inputs": fingerprint(list(inputs))}, list(upstream))
        fn = self.stages[name]

        def work(where: Path) -> dict | None:
            cfg = base.copy()
            cfg.out = str(where)
            return fn(cfg, where)

        outcome = run_cached(name, folder, key, work, force=self.force, log=log.info,
                             atomic=name not in RESUMABLE)
        self.outcomes.append(outcome)
        return outcome

    def attempt(self, what: str, fn: Callable[[], object]) -> object | None:
        """Run ``fn``; on failure record it (one sapling's failure must not lose the others)."""
        try:
            return fn()
        except (InputError, Exception, SystemExit) as err:  # noqa: B014 - SystemExit: a stage's exit(2)
            msg = f"{type(err).__name__}: {err}"
            log.error("%s failed: %s", what, msg)
            self.failures.append({"what": what, "error": msg,
                                  "traceback": traceback.format_exc(limit=6)})
            return None

    def summary(self, seconds: float) -> dict:
        return {
            "plot": str(self.cfg.plot), "seconds": seconds,
            "stages": [{"stage": o.name, "folder": str(o.folder.relative_to(self.out)), "status": o.status,
                        "seconds": round(o.seconds, 2), "cpu_seconds": round(o.cpu_seconds, 2)}
                       for o in self.outcomes],
            "n_done": sum(o.status == "done" for o in self.outcomes),
            "n_cached": sum(o.status == "cached" for o in self.outcomes),
            "failures": self.failures,
        }


def read_json(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise InputError(path, f"cannot read JSON: {err}") from None


def sapling_centres(domes: list[dict]) -> dict[str, list[float]]:
    """One centre in ``M1`` per sapling id: its dome in the first session (the one ``link_domes`` keys on)."""
    out: dict[str, list[float]] = {}
    for d in sorted(domes, key=lambda d: (str(d["session"]), int(d.get("t_start_ns", 0)))):
        if d.get("centre_M") is not None:
            out.setdefault(str(d["sapling_id"]), [float(c) for c in d["centre_M"]])
    return out


def run_plot(cfg: DictConfig, out: Path, stages: dict[str, StageFn]) -> dict:
    """All levels for the plot at ``cfg.plot`` into ``out``; returns the ``run.json`` summary."""
    from sapling_jax.pipeline import steps, summary

    t0 = time.perf_counter()
    run = PlotRun(cfg, Path(out), stages)
    plot = Path(cfg.plot)
    sessions = steps.list_sessions(plot, cfg.get("sessions"))
    georefs = steps.georef_sessions(run, sessions)
    merged = steps.merge(run, sessions, georefs)
    domes = steps.domes(run, sessions, merged)
    wanted = {str(s) for s in (cfg.get("saplings") or [])}
    centres = sapling_centres(domes)
    per_sapling = {}
    for dome in domes:
        if wanted and str(dome["sapling_id"]) not in wanted:
            continue
        per_sapling[(str(dome["sapling_id"]), str(dome["session"]))] = steps.sapling(
            run, plot, dome, merged, centres.get(str(dome["sapling_id"])))
    changes = steps.changes(run, per_sapling)
    tables = summary.write_outputs(run, plot, sessions, merged, georefs, domes, per_sapling, changes)
    result = {**run.summary(time.perf_counter() - t0),
              "report": str(run.out / "report" / "report.html"),
              "tables": {k: [str(p) for p in v] for k, v in tables.items()},
              "n_saplings": len({k[0] for k in per_sapling}),
              "n_reconstructions": sum("traits" in r for r in per_sapling.values())}
    write_json(run.out / "run.json", result)
    return result
