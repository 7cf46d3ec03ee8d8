"""A reconstructed cloud against a reference surface sample: accuracy, completeness, F-score.

With ``d(p, Q) = min_q ‖p − q‖`` (nearest neighbour, scipy ``cKDTree``) and threshold ``τ``:

- accuracy ``= mean_{p∈P} d(p, Q)`` (pred → ref), completeness ``= mean_{q∈Q} d(q, P)`` (ref → pred),
  chamfer ``= (accuracy + completeness) / 2``;
- precision@τ ``= |{p : d(p, Q) < τ}| / |P|``, recall@τ ``= |{q : d(q, P) < τ}| / |Q|``,
  F-score@τ ``= 2 P R / (P + R)`` (Knapitsch et al., Tanks and Temples).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

DEFAULT_THRESHOLDS = (0.01, 0.02, 0.05, 0.10)


def _xyz(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name}: expected (N, 3) points, got shape {a.shape}")
    if len(a) == 0:
        raise ValueError(f"{name}: empty cloud")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: {int((~np.isfinite(a)).any(axis=1).sum())} points are not finite")
    return a


def threshold_key(t: float) -> str:
    """``0.02 -> "0.02"``: the suffix of ``precision@…``/``recall@…``/``fscore@…`` keys."""
    return f"{t:g}"


def nearest_distances(src, dst) -> np.ndarray:
    """``d(p, dst)`` for every ``p`` in ``src``: Euclidean distance to the nearest point of ``dst``."""
    src, dst = _xyz(src, "src"), _xyz(dst, "dst")
    return cKDTree(dst).query(src, k=1, workers=-1)[0]


def compare_clouds(pred_xyz, ref_xyz, thresholds=DEFAULT_THRESHOLDS) -> dict:
    """Accuracy / completeness / chamfer (metres) and precision / recall / F-score at each threshold.

    Keys: ``accuracy_m, completeness_m, chamfer_m, accuracy_median_m, completeness_median_m,
    n_pred, n_ref`` and ``precision@<t>, recall@<t>, fscore@<t>`` for ``t`` in ``thresholds``
    (formatted with :func:`threshold_key`, e.g. ``fscore@0.02``).
    """
    pred, ref = _xyz(pred_xyz, "pred_xyz"), _xyz(ref_xyz, "ref_xyz")
    d_pr = nearest_distances(pred, ref)
    d_rp = nearest_distances(ref, pred)
    out = {
        "accuracy_m": float(d_pr.mean()),
        "completeness_m": float(d_rp.mean()),
        "chamfer_m": float(0.5 * (d_pr.mean() + d_rp.mean())),
        "accuracy_median_m": float(np.median(d_pr)),
        "completeness_median_m": float(np.median(d_rp)),
        "n_pred": len(pred),
        "n_ref": len(ref),
    }
    for t in thresholds:
        p = float((d_pr < t).mean())
        r = float((d_rp < t).mean())
        k = threshold_key(t)
        out[f"precision@{k}"] = p
        out[f"recall@{k}"] = r
        out[f"fscore@{k}"] = 0.0 if p + r == 0 else 2 * p * r / (p + r)
    return out


def reference_column(xyz, centre_xy, half_width_m: float, height_m: float) -> np.ndarray:
    """(2, 3) box of a reference scan (TLS) around one sapling, independent of the reconstruction compared to it.

    The square column ``|x − c_x|, |y − c_y| ≤ half_width_m`` about the sapling's dome centre ``c``, from the
    lowest reference point inside it (the ground) up ``height_m``: the whole sapling, not the part a NeRF found.
    """
    xyz = _xyz(xyz, "xyz")
    c = np.asarray(centre_xy, dtype=np.float64)[:2]
    inside = np.all(np.abs(xyz[:, :2] - c) <= half_width_m, axis=1)
    if not inside.any():
        raise ValueError(f"no reference point within {half_width_m} m of the centre {c.tolist()}")
    z0 = float(xyz[inside, 2].min())
    return np.array([[c[0] - half_width_m, c[1] - half_width_m, z0], [c[0] + half_width_m, c[1] + half_width_m,
                                                                      z0 + height_m]])
