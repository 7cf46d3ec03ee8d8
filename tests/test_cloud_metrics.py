"""Cloud accuracy / completeness / F-score against analytic answers, brute force and open3d."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from sapling_jax.eval.cloud_metrics import compare_clouds, nearest_distances

try:
    from tests.conftest import real_path
except ImportError:
    from conftest import real_path


def grid(n: int = 20, spacing: float = 0.1) -> np.ndarray:
    u = np.arange(n) * spacing
    x, y = np.meshgrid(u, u, indexing="ij")
    return np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)


def test_offset_plane_analytic():
    ref = grid()
    pred = ref + [0.0, 0.0, 0.015]  # every nearest neighbour is straight below/above, 1.5 cm away
    m = compare_clouds(pred, ref, thresholds=(0.01, 0.02, 0.05, 0.10))
    assert m["accuracy_m"] == pytest.approx(0.015) and m["completeness_m"] == pytest.approx(0.015)
    assert m["chamfer_m"] == pytest.approx(0.015)
    assert m["precision@0.01"] == 0 and m["recall@0.01"] == 0 and m["fscore@0.01"] == 0
    for t in ("0.02", "0.05", "0.1"):
        assert m[f"precision@{t}"] == 1 and m[f"recall@{t}"] == 1 and m[f"fscore@{t}"] == 1


def test_half_missing_prediction():
    ref = grid()
    pred = ref[ref[:, 0] < 0.95]  # the half x < 0.95 (10 of 20 columns)
    m = compare_clouds(pred, ref, thresholds=(0.05, 0.15))
    assert m["accuracy_m"] == 0 and m["precision@0.05"] == 1
    assert m["recall@0.05"] == pytest.approx(0.5)
    assert m["fscore@0.05"] == pytest.approx(2 * 0.5 / 1.5)
    assert m["recall@0.15"] == pytest.approx(0.55)  # the first missing column is 0.1 m away
    # missing columns k = 1..10 lie 0.1·k from the kept half
    assert m["completeness_m"] == pytest.approx(0.5 * np.mean(0.1 * np.arange(1, 11)))


def test_matches_brute_force_and_open3d():
    rng = np.random.default_rng(0)
    ref = rng.uniform(-1, 1, (700, 3))
    pred = ref[:500] + rng.normal(0, 0.02, (500, 3))
    d_pr = cdist(pred, ref).min(axis=1)
    d_rp = cdist(ref, pred).min(axis=1)
    np.testing.assert_allclose(nearest_distances(pred, ref), d_pr, rtol=0, atol=1e-12)
    m = compare_clouds(pred, ref)
    assert m["accuracy_m"] == pytest.approx(d_pr.mean(), abs=1e-12)
    assert m["completeness_m"] == pytest.approx(d_rp.mean(), abs=1e-12)
    p, r = (d_pr < 0.02).mean(), (d_rp < 0.02).mean()
    assert m["fscore@0.02"] == pytest.approx(2 * p * r / (p + r), abs=1e-12)
    o3d = pytest.importorskip("open3d")
    a, b = o3d.geometry.PointCloud(), o3d.geometry.PointCloud()
    a.points, b.points = o3d.utility.Vector3dVector(pred), o3d.utility.Vector3dVector(ref)
    np.testing.assert_allclose(np.asarray(a.compute_point_cloud_distance(b)), d_pr, atol=1e-9)


@pytest.mark.real
def test_real_tree_subsample_against_itself():
    xyz = np.loadtxt(real_path("trees", "adtree_tree1.xyz"), usecols=(0, 1, 2), max_rows=20000)
    pred = xyz[::2]
    m = compare_clouds(pred, xyz)
    assert m["accuracy_m"] == 0 and m["precision@0.01"] == 1
    # kept points are at distance 0; the dropped ones (odd rows) by chunked brute force
    d_dropped = np.concatenate([cdist(c, pred).min(axis=1) for c in np.array_split(xyz[1::2], 8)])
    assert m["completeness_m"] == pytest.approx(d_dropped.sum() / len(xyz), abs=1e-12)
    assert m["recall@0.01"] == pytest.approx(((d_dropped < 0.01).sum() + len(pred)) / len(xyz), abs=1e-12)


def test_bad_input():
    with pytest.raises(ValueError, match="empty"):
        compare_clouds(np.zeros((0, 3)), grid())
    with pytest.raises(ValueError, match="not finite"):
        compare_clouds(np.array([[np.nan, 0, 0]]), grid())
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        compare_clouds(np.zeros((4, 2)), grid())
