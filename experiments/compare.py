"""``sapling-jax compare cloud=CLOUD reference=CLOUD out=DIR``: a cloud (NeRF) against a reference (TLS).

Writes ``compare.json`` (box, accuracy/completeness/chamfer, precision/recall/F-score at each threshold,
and the traits of both clouds side by side), ``compare-<name>.png`` (F-score over the threshold) and the
trait products of both cropped clouds under ``cloud/`` and ``reference/``. A cloud whose traits were measured
already (``cloud_traits=`` / ``reference_traits=``: a ``traits.json`` of the traits stage) is not measured
again: ``sapling-jax run`` passes the sapling's own traits and the TLS traits it measures once per sapling, so
``compare.json`` records where they came from instead of repeating the skeletons.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from experiments.traits import write_traits  # noqa: E402
from sapling_jax.eval.cloud_metrics import threshold_key  # noqa: E402
from sapling_jax.io import InputError, read_cloud, write_figure, write_json  # noqa: E402
from sapling_jax.pipeline.app import stage_app, to_container  # noqa: E402
from sapling_jax.traits.compare import TABLE_KEYS, compare_geometry, crop, sapling_box  # noqa: E402
from sapling_jax.traits.measure import measure_traits  # noqa: E402

log = logging.getLogger("sapling_jax.compare")


def read_traits_json(path: Path) -> dict:
    """A ``traits.json`` record (the traits stage's summary); InputError when it is not one."""
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(path, f"cannot read traits JSON: {err}") from None
    missing = [k for k in TABLE_KEYS if k not in record]
    if missing:
        raise InputError(path, f"not a traits.json record: no {', '.join(missing)}")
    return record


@stage_app("compare")
def main(cfg: DictConfig, out: Path) -> dict:
    cloud_path, ref_path = Path(cfg.cloud), Path(cfg.reference)
    name = cfg.name or f"{cloud_path.stem}-vs-{ref_path.stem}"
    cloud, ref = read_cloud(cloud_path), read_cloud(ref_path)
    cloud = cloud.select(np.all(np.isfinite(cloud.xyz), axis=1))
    ref = ref.select(np.all(np.isfinite(ref.xyz), axis=1))
    if cfg.keep_labels is not None:  # e.g. [0, 1]: wood and leaf of a labelled TLS scan, no ground
        keep = [int(k) for k in cfg.keep_labels]
        cloud = cloud if cloud.labels is None else cloud.select(np.isin(cloud.labels, keep))
        ref = ref if ref.labels is None else ref.select(np.isin(ref.labels, keep))
    if len(cloud) == 0:
        raise InputError(cloud_path, "no finite points")
    box = np.asarray(cfg.box, dtype=np.float64) if cfg.box is not None else sapling_box(cloud.xyz, cfg.margin_m)
    thresholds = tuple(float(t) for t in cfg.thresholds_m)
    try:
        metrics = compare_geometry(cloud, ref, box, thresholds)
    except InputError as err:
        raise InputError(ref_path, err.problem) from None
    summary = {"cloud": str(cloud_path), "reference": str(ref_path), "box": box, **metrics}
    if cfg.traits_enabled:
        tcfg = to_container(cfg.traits)
        measured, sources = {}, {}
        for key, path, c in (("cloud", cloud_path, cloud), ("reference", ref_path, ref)):
            given = cfg.get(f"{key}_traits")
            if given is not None:
                measured[key], sources[key] = read_traits_json(Path(given)), str(given)
                continue
            c = crop(c, box)
            try:
                traits = measure_traits(c, tcfg, name=key, progress=bool(cfg.progress))
            except InputError as err:
                raise InputError(path, err.problem) from None
            measured[key], sources[key] = write_traits(out / key, c, traits), str(Path(key) / "traits.json")
        summary["traits"] = {k: {name: s.get(k) for name, s in measured.items()} for k in TABLE_KEYS}
        summary["traits_source"] = sources
    fig, ax = plt.subplots(figsize=(5, 4), dpi=120)
    t_cm = [t * 100 for t in thresholds]
    for kind in ("precision", "recall", "fscore"):
        ax.plot(t_cm, [metrics[f"{kind}@{threshold_key(t)}"] for t in thresholds], "o-", label=kind)
    ax.set_xlabel("threshold (cm)")
    ax.set_ylim(0, 1.02)
    ax.legend()
    ax.set_title(f"{name}\nchamfer {metrics['chamfer_m'] * 100:.2f} cm", fontsize=9)
    fig.tight_layout()
    write_figure(out / f"compare-{name}.png", fig)
    write_json(out / "compare.json", summary)
    log.info("%s: F-score@2cm %.3f, chamfer %.4f m", name, metrics.get("fscore@0.02", float("nan")),
             metrics["chamfer_m"])
    return summary


if __name__ == "__main__":
    main()
