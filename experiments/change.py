"""``sapling-jax change before=CLOUD after=CLOUD out=DIR [before_traits=DIR after_traits=DIR]``: change of one
sapling between two sessions.

Writes ``change.json`` (``T_B_A``, ICP fit, cloud-to-cloud distances, lost/new branches with their
locations, trait deltas, KDE Jensen–Shannon distance, where each session's traits came from),
``change-<name>.png`` (before red, after yellow, lost branches circled) and the two ``traits-*.json`` records.
A session whose traits stage ran already (``before_traits=`` / ``after_traits=``: its ``out=`` folder, with
``traits.json`` and ``skeleton-<name>.pcd``) is not measured again; its record must belong to that cloud
(same finite point count). ``after_views=`` / ``before_views=``: the session's cameras (nerfstudio
``transforms.json``, e.g. its ``sfm/transforms.json``, in its cloud's frame): a branch the other session's cameras
do not see is reported under ``lost_not_observed`` / ``new_not_observed``, not as lost / new (and a part off the
bole-joined skeleton under ``lost_off_sapling`` / ``new_off_sapling``).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from experiments.traits import measure_file, read_traits
from sapling_jax.io import Cloud, Frames, InputError, read_cloud, read_transforms_json, write_figure, write_json
from sapling_jax.pipeline.app import stage_app, to_container
from sapling_jax.traits.change import ChangeParams, SessionTraits, detect_change
from sapling_jax.traits.plots import change_figure

log = logging.getLogger("sapling_jax.change")


def session(cloud_path: Path, traits_dir, tcfg: dict, tag: str, progress: bool) -> tuple[Cloud, SessionTraits, str]:
    """The finite points of ``cloud_path`` and their traits: read from ``traits_dir`` when given, else measured."""
    if traits_dir is None:
        cloud, traits = measure_file(cloud_path, tcfg, tag, progress)
        return cloud, SessionTraits.from_traits(traits), "measured"
    cloud = read_cloud(cloud_path)
    cloud = cloud.select(np.all(np.isfinite(cloud.xyz), axis=1))
    return cloud, read_traits(Path(traits_dir), len(cloud)), str(traits_dir)


def views(path) -> Frames | None:
    """The cameras of a session (``transforms.json``; the images need not be there), or None."""
    return None if path is None else read_transforms_json(Path(path), check_images=False)


@stage_app("change")
def main(cfg: DictConfig, out: Path) -> dict:
    before_path, after_path = Path(cfg.before), Path(cfg.after)
    name = cfg.name or f"{before_path.stem}-{after_path.stem}"
    tcfg = to_container(cfg.traits)
    try:  # before any work
        params = ChangeParams(**to_container(cfg.change))
    except (TypeError, ValueError) as err:
        raise InputError(None, f"bad change settings: {err}") from None
    before_views, after_views = views(cfg.get("before_views")), views(cfg.get("after_views"))
    cb, tb, src_b = session(before_path, cfg.before_traits, tcfg, "before", bool(cfg.progress))
    ca, ta, src_a = session(after_path, cfg.after_traits, tcfg, "after", bool(cfg.progress))
    ch = detect_change(cb.xyz, tb, ca.xyz, ta, params, cb.labels, ca.labels, before_views, after_views)
    after_in_B = ca.transformed(ch.T_B_A).xyz
    fig = change_figure(cb.xyz, after_in_B, [b.base_xyz for b in ch.lost], [b.base_xyz for b in ch.new],
                        f"{name}: {len(ch.lost)} lost, {len(ch.new)} new branches")
    write_figure(out / f"change-{name}.png", fig)
    write_json(out / "traits-before.json", tb.record)
    write_json(out / "traits-after.json", ta.record)
    summary = {"before": str(before_path), "after": str(after_path), **ch.summary(),
               "traits_source": {"before": src_b, "after": src_a},
               "config": {"change": to_container(cfg.change), "traits": tcfg}}
    write_json(out / "change.json", summary)
    log.info("%s: %d lost, %d new branches (undecidable — not observed: %d, %d; off the sapling: %d, %d), "
             "dLWR %.2f, KDE JS %.3f", name, len(ch.lost), len(ch.new), len(ch.lost_not_observed),
             len(ch.new_not_observed), len(ch.lost_off_sapling), len(ch.new_off_sapling),
             ch.deltas["delta_lwr"], ch.kde_js)
    return summary


if __name__ == "__main__":
    main()
