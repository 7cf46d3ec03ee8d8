"""Paper tables: size grouping as in the paper, mean ± std matching numpy, three formats."""

from __future__ import annotations

import csv

import numpy as np

from sapling_jax.pipeline.tables import mean_std_table, nvs_table, size_range, traits_table, write_table


def test_size_ranges_follow_the_paper():
    assert size_range(0.6) == "0.5–0.75 m"
    assert size_range(0.75) == "0.75–1.0 m"
    assert size_range(1.0) == "> 1.0 m" and size_range(2.89) == "> 1.0 m"
    assert size_range(0.3) == "< 0.5 m" and size_range(None) == "unknown"


def test_nvs_table_groups_and_means(tmp_path):
    rows = [dict(sapling="s1", session="a", height_m=0.6, psnr=20.0, ssim=0.7, lpips=0.3, n_test=5),
            dict(sapling="s2", session="a", height_m=0.7, psnr=22.0, ssim=0.5, lpips=0.5, n_test=5),
            dict(sapling="s3", session="a", height_m=1.4, psnr=18.0, ssim=0.4, lpips=0.6, n_test=5)]
    t = nvs_table(rows)
    mean = [r for r in t.rows if r["sapling"] == "mean"]
    assert len(mean) == 1 and mean[0]["psnr"] == 21.0 and np.isclose(mean[0]["ssim"], 0.6)
    paths = write_table(t, tmp_path / "table_nvs")
    assert [p.suffix for p in paths] == [".csv", ".md", ".tex"]
    back = list(csv.DictReader(open(paths[0])))
    assert [r["sapling"] for r in back] == ["s1", "s2", "mean", "s3"]
    assert "\\toprule" in paths[2].read_text() and "| s3 |" in paths[1].read_text()


def test_traits_table_orders_sources():
    t = traits_table([dict(sapling="s1", session="a", source="tls", height_m=1.0),
                      dict(sapling="s1", session="a", source="nerf", height_m=1.01),
                      dict(sapling="s1", session="a", source="truth", height_m=1.0)])
    assert [r["source"] for r in t.rows] == ["truth", "nerf", "tls"]


def test_mean_std_matches_numpy():
    rng = np.random.default_rng(0)
    recs = [dict(lr=lr, seed=s, psnr=float(rng.normal(20, 1))) for lr in ("1e-2", "3e-3") for s in range(4)]
    t = mean_std_table(recs, ["lr"], ["psnr"])
    for row in t.rows:
        v = np.array([r["psnr"] for r in recs if r["lr"] == row["lr"]])
        assert row["n"] == 4 and row["psnr"] == f"{v.mean():.4g} ± {v.std(ddof=1):.2g}"


def test_nvs_size_group_comes_from_the_tls_height(tmp_path):
    """A NeRF cloud 1.3 m tall (floaters) of a 0.84 m sapling: the paper groups by the TLS height."""
    from sapling_jax.pipeline.summary import table_rows

    metrics = {"psnr": 21.0, "ssim": 0.6, "lpips": 0.3, "per_image": [{}, {}]}
    with_tls = {"metrics": metrics, "traits": {"height_m": 1.3},
                "compare": {"traits": {"height_m": {"cloud": 1.3, "reference": 0.84}}}}
    nerf_only = {"metrics": metrics, "traits": {"height_m": 0.6}}
    nvs, _ = table_rows(tmp_path, {("s1", "a"): with_tls, ("s2", "a"): nerf_only})
    t = nvs_table(nvs)
    by = {r["sapling"]: r for r in t.rows}
    assert by["s1"]["size range"] == "0.75–1.0 m" and by["s1"]["height_source"] == "tls"
    assert by["s1"]["height_m"] == 0.84
    assert by["s2"]["size range"] == "0.5–0.75 m" and by["s2"]["height_source"] == "nerf"
