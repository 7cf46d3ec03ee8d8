"""ASCII ``.xyz`` clouds: one point per row, ``x y z`` optionally followed by ``r g b`` (0–255)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import write_text
from .cloud import Cloud
from .errors import InputError
from .text import data_lines, parse_float


def read_xyz(path: str | Path) -> Cloud:
    """Rows of 3 (``x y z``) or 6 (``x y z r g b``, colour 0–255) numbers, whitespace or comma separated."""
    rows, width = [], None
    for lineno, line in data_lines(path):
        tok = line.replace(",", " ").split()
        if width is None:
            if len(tok) not in (3, 6):
                raise InputError(path, f"row has {len(tok)} columns, expected 3 (x y z) or 6 (x y z r g b)", lineno)
            width = len(tok)
        elif len(tok) != width:
            raise InputError(path, f"row has {len(tok)} columns, expected {width}", lineno)
        rows.append([parse_float(t, path, lineno) for t in tok])
    data = np.asarray(rows, dtype=np.float64).reshape(-1, width or 3)
    rgb = None
    if width == 6:
        if data[:, 3:].min(initial=0) < 0 or data[:, 3:].max(initial=0) > 255:
            raise InputError(path, "colour values outside 0–255")
        rgb = data[:, 3:] / 255.0
    return Cloud(data[:, :3], rgb)


def write_xyz(path: str | Path, cloud: Cloud) -> Path:
    """``x y z`` with 17 significant digits (lossless float64), plus ``r g b`` 0–255 when coloured."""
    if cloud.rgb is None:
        lines = [f"{x:.17g} {y:.17g} {z:.17g}" for x, y, z in cloud.xyz]
    else:
        rgb8 = np.clip(np.round(cloud.rgb.astype(np.float64) * 255), 0, 255).astype(int)
        lines = [f"{x:.17g} {y:.17g} {z:.17g} {r} {g} {b}"
                 for (x, y, z), (r, g, b) in zip(cloud.xyz, rgb8, strict=True)]
    return write_text(path, "".join(line + "\n" for line in lines))
