"""``report.html``: one static page with every table and plot of a plot run.

Images are referenced by paths relative to the page, so the report folder can be copied or
zipped whole. A few lines of script mark each image's load state on the page (``data-images-ok``
/ ``data-images-broken`` on ``<body>``, and a visible note on a broken image) — for the reader,
and for the headless-Chromium test that checks every image renders.
"""

from __future__ import annotations

import html
import os
from dataclasses import dataclass, field
from pathlib import Path

from sapling_jax.io.atomic import write_text
from sapling_jax.pipeline.tables import Table, format_cell

_STYLE = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1200px;color:#222}
h1{border-bottom:2px solid #2d6a4f}h2{color:#2d6a4f;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}th{background:#e9f5ee}
td:first-child,th:first-child{text-align:left}
figure{display:inline-block;margin:.4em;vertical-align:top;text-align:center}
figure img{max-width:560px;max-height:420px;border:1px solid #ddd}
figcaption{font-size:.85em;color:#555}.broken{outline:3px solid #c00}
.meta{color:#555;font-size:.9em}
"""

_SCRIPT = """
window.addEventListener('load', function () {
  var ok = 0, bad = 0;
  document.querySelectorAll('img').forEach(function (im) {
    if (im.complete && im.naturalWidth > 0) { ok++; } else { bad++; im.classList.add('broken');
      im.insertAdjacentHTML('afterend', '<div class="broken">image missing: ' + im.getAttribute('src') + '</div>'); }
  });
  document.body.setAttribute('data-images-ok', ok);
  document.body.setAttribute('data-images-broken', bad);
});
"""


@dataclass
class Section:
    title: str
    text: str = ""
    tables: list[Table] = field(default_factory=list)
    images: list[tuple[Path, str]] = field(default_factory=list)  # (path, caption)


def table_html(table: Table) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in table.columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(format_cell(row.get(c)))}</td>" for c in table.columns) + "</tr>"
        for row in table.rows)
    cap = f"<caption>{html.escape(table.caption)}</caption>" if table.caption else ""
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def render_report(title: str, sections: list[Section], page: Path, meta: str = "") -> str:
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
             f"<style>{_STYLE}</style><script>{_SCRIPT}</script></head><body>",
             f"<h1>{html.escape(title)}</h1>"]
    if meta:
        parts.append(f"<p class='meta'>{html.escape(meta)}</p>")
    for sec in sections:
        parts.append(f"<h2>{html.escape(sec.title)}</h2>")
        if sec.text:
            parts.append(f"<p>{html.escape(sec.text)}</p>")
        parts.extend(table_html(t) for t in sec.tables)
        for img, caption in sec.images:
            rel = os.path.relpath(Path(img).resolve(), page.parent.resolve())
            parts.append(f"<figure><img src='{html.escape(rel)}' alt='{html.escape(caption)}'>"
                         f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(page: Path, title: str, sections: list[Section], meta: str = "") -> Path:
    """Write the HTML report atomically and return its path."""
    page = Path(page)
    return write_text(page, render_report(title, sections, page, meta))
