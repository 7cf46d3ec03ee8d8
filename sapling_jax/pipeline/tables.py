"""The paper's tables, and sweep tables with mean ± std.

* Table II (novel-view synthesis): PSNR / SSIM / LPIPS per sapling and session, grouped by the
  paper's size ranges (0.5–0.75 m, 0.75–1.0 m, > 1.0 m; < 0.5 m kept as its own group).
* Table I (traits): height, LWR and bifurcations per sapling, one row per source (NeRF, TLS,
  ground truth when the world is synthetic).
* Sweeps: many runs (Hydra multirun jobs) collected into one table, grouped by their overrides
  with the seed removed, each metric as mean ± std over the group.

A :class:`Table` is written as CSV, Markdown and LaTeX (booktabs) side by side.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sapling_jax.io.atomic import write_text

SIZE_RANGES: tuple[tuple[str, float, float], ...] = (
    ("< 0.5 m", 0.0, 0.5),
    ("0.5–0.75 m", 0.5, 0.75),
    ("0.75–1.0 m", 0.75, 1.0),
    ("> 1.0 m", 1.0, math.inf),
)


def size_range(height_m: float | None) -> str:
    """The paper's size group of a sapling of height ``height_m``."""
    if height_m is None or not np.isfinite(height_m):
        return "unknown"
    for name, lo, hi in SIZE_RANGES:
        if lo <= height_m < hi:
            return name
    return SIZE_RANGES[-1][0]


@dataclass
class Table:
    """Rows of named cells; ``caption`` goes into the LaTeX and Markdown output."""

    columns: list[str]
    rows: list[dict] = field(default_factory=list)
    caption: str = ""

    def add(self, **cells) -> None:
        self.rows.append(cells)


def format_cell(value, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, (float, np.floating)):
        if not np.isfinite(value):
            return "–"
        return f"{value:.{digits}f}"
    return str(value)


def to_csv(table: Table) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=table.columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in table.rows:
        writer.writerow({c: ("" if row.get(c) is None else row.get(c)) for c in table.columns})
    return buf.getvalue()


def to_markdown(table: Table) -> str:
    lines = [f"**{table.caption}**", ""] if table.caption else []
    lines.append("| " + " | ".join(table.columns) + " |")
    lines.append("|" + "|".join("---" for _ in table.columns) + "|")
    for row in table.rows:
        lines.append("| " + " | ".join(format_cell(row.get(c)) for c in table.columns) + " |")
    return "\n".join(lines) + "\n"


def _tex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#"),
                 ("±", r"$\pm$"), ("–", "--"), ("<", r"$<$"), (">", r"$>$")):
        text = text.replace(a, b)
    return text


def to_latex(table: Table) -> str:
    lines = [r"\begin{table}[t]", r"\centering", r"\begin{tabular}{" + "l" * len(table.columns) + "}", r"\toprule",
             " & ".join(_tex_escape(c) for c in table.columns) + r" \\", r"\midrule"]
    for row in table.rows:
        lines.append(" & ".join(_tex_escape(format_cell(row.get(c))) for c in table.columns) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    if table.caption:
        lines.append(r"\caption{" + _tex_escape(table.caption) + "}")
    lines.append(r"\end{table}")
    return "\n".join(lines) + "\n"


def write_table(table: Table, stem: Path) -> list[Path]:
    """Write ``stem.csv``, ``stem.md`` and ``stem.tex`` atomically; return the paths."""
    stem = Path(stem)
    out = []
    for suffix, render in ((".csv", to_csv), (".md", to_markdown), (".tex", to_latex)):
        out.append(write_text(stem.with_suffix(suffix), render(table)))
    return out


def nvs_table(rows: Iterable[dict], lpips_net: str = "alex") -> Table:
    """Paper Table II from per-(sapling, session) rows with ``sapling, session, height_m, psnr, ssim, lpips``
    (and ``height_source``: which cloud the height, hence the size group, comes from).

    Rows are sorted into size groups, each group followed by its mean row.
    """
    rows = list(rows)
    table = Table(["size range", "sapling", "session", "height_m", "height_source", "psnr", "ssim", "lpips", "n_test"],
                  caption=f"Novel-view synthesis on held-out views (LPIPS: {lpips_net})")
    for name, _, _ in (*SIZE_RANGES, ("unknown", 0, 0)):
        group = [r for r in rows if size_range(r.get("height_m")) == name]
        if not group:
            continue
        for r in sorted(group, key=lambda r: (str(r.get("sapling")), str(r.get("session")))):
            table.add(**{"size range": name, **{k: r.get(k) for k in table.columns if k != "size range"}})
        if len(group) > 1:
            table.add(**{"size range": name, "sapling": "mean", "session": "",
                         **{k: _nanmean([r.get(k) for r in group]) for k in ("height_m", "psnr", "ssim", "lpips")}})
    return table


def traits_table(rows: Iterable[dict]) -> Table:
    """Paper Table I from rows with ``sapling, session, source, height_m, lwr, bifurcations_deg3, …``."""
    table = Table(["sapling", "session", "source", "height_m", "lwr", "bifurcations_deg3", "bifurcations_sum",
                   "n_points"], caption="Sapling traits: NeRF vs TLS (and ground truth where known)")
    order = {"truth": 0, "nerf": 1, "tls": 2}
    for r in sorted(rows, key=lambda r: (str(r.get("sapling")), str(r.get("session")),
                                         order.get(str(r.get("source")).lower(), 9))):
        table.add(**{k: r.get(k) for k in table.columns})
    return table


def _nanmean(values: Sequence) -> float | None:
    v = np.array([x for x in values if x is not None], dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else None


def mean_std_table(records: Sequence[dict], group_keys: Sequence[str], metrics: Sequence[str],
                   caption: str = "") -> Table:
    """Group ``records`` by ``group_keys`` and give each metric as ``mean ± std`` (and the count)."""
    groups: dict[tuple, list[dict]] = {}
    for rec in records:
        groups.setdefault(tuple(str(rec.get(k, "")) for k in group_keys), []).append(rec)
    table = Table([*group_keys, "n", *metrics], caption=caption)
    for gk in sorted(groups):
        recs = groups[gk]
        row = dict(zip(group_keys, gk))
        row["n"] = len(recs)
        for m in metrics:
            v = np.array([r[m] for r in recs if r.get(m) is not None], dtype=np.float64)
            v = v[np.isfinite(v)]
            row[m] = "–" if not len(v) else (f"{v.mean():.4g} ± {v.std(ddof=1) if len(v) > 1 else 0.0:.2g}")
        table.add(**row)
    return table
