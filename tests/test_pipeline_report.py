"""The HTML report renders its images in headless Chromium and flags missing ones."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from conftest import chromium_image_check  # noqa: E402

from sapling_jax.pipeline.report import Section, write_report  # noqa: E402
from sapling_jax.pipeline.tables import Table  # noqa: E402


def _png(path):
    fig, ax = plt.subplots(figsize=(2, 2))
    ax.plot([0, 1], [1, 0])
    fig.savefig(path)
    plt.close(fig)
    return path


def test_report_images_render_in_chromium(tmp_path):
    plots = tmp_path / "plots"
    plots.mkdir()
    t = Table(["sapling", "psnr"], [dict(sapling="s1", psnr=21.5)], caption="t")
    page = write_report(tmp_path / "report" / "report.html", "Plot", [
        Section("Top view", images=[(_png(plots / "a.png"), "a"), (_png(plots / "b.png"), "b")]),
        Section("NVS", tables=[t])])
    html = page.read_text()
    assert "../plots/a.png" in html and "<td>21.500</td>" in html
    assert chromium_image_check(page) == (2, 0)
    (plots / "b.png").unlink()
    assert chromium_image_check(page) == (1, 1)
