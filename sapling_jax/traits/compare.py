"""A cloud against a reference (NeRF vs TLS): geometry metrics in the sapling box and traits side by side.

Both clouds are cropped to the sapling box (given, or the cloud's bounding box grown by ``margin_m``)
before :func:`sapling_jax.eval.cloud_metrics.compare_clouds` (accuracy, completeness, chamfer,
precision/recall/F-score at 1/2/5/10 cm); the traits of the two cropped clouds make the paper's
NeRF-vs-TLS table.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from sapling_jax.eval.cloud_metrics import DEFAULT_THRESHOLDS, compare_clouds
from sapling_jax.io.cloud import Cloud
from sapling_jax.io.errors import InputError
from sapling_jax.traits.measure import Traits

TABLE_KEYS = ("height_m", "bifurcations_deg3", "bifurcations_sum", "n_leaf", "n_wood", "lwr", "n_points")


def sapling_box(xyz: np.ndarray, margin_m: float = 0.05) -> np.ndarray:
    """(2, 3) [min, max] of the finite points, grown by ``margin_m``."""
    ok = np.all(np.isfinite(xyz), axis=1)
    return np.stack([xyz[ok].min(axis=0) - margin_m, xyz[ok].max(axis=0) + margin_m])


def crop(cloud: Cloud, box: np.ndarray) -> Cloud:
    """Points of ``cloud`` inside the axis-aligned ``box`` (2, 3)."""
    inside = np.all((cloud.xyz >= box[0]) & (cloud.xyz <= box[1]), axis=1)
    return cloud.select(inside)


def compare_geometry(cloud: Cloud, reference: Cloud, box: np.ndarray,
                     thresholds=DEFAULT_THRESHOLDS) -> dict:
    """``compare_clouds`` of the two clouds cropped to ``box``; InputError when one is empty there."""
    a, b = crop(cloud, box), crop(reference, box)
    for name, c in (("cloud", a), ("reference", b)):
        if len(c) == 0:
            raise InputError(None, f"the {name} has no points inside the sapling box {box.tolist()}")
    return compare_clouds(a.xyz, b.xyz, thresholds)


def traits_table(traits: Mapping[str, Traits]) -> dict[str, dict[str, float]]:
    """``{trait: {source: value}}`` for the table keys (the paper's NeRF-vs-TLS table)."""
    summaries = {name: t.summary() for name, t in traits.items()}
    return {k: {name: s[k] for name, s in summaries.items()} for k in TABLE_KEYS}
