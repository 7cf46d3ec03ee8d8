"""ASCII ``.xyz`` clouds: one point per row, ``x y z`` optionally followed by ``r g b`` (0–255)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from .atomic import write_text
from .cloud import Cloud
from .errors import InputError
from .text import data_lines, parse_float


def read_xyz(path: str | Path) -> Cloud:
    """Rows of 3 (``x y z``) or 6 (``x y z r g b``, colour 0–255) numbers, whitespace or comma separated."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    data = _fast_table(path)
    if data is None:  # something is off: the row-by-row parser finds and names the bad line
        data = _checked_table(path)
    rgb = None
    if data.shape[1] == 6:
        if data[:, 3:].min(initial=0) < 0 or data[:, 3:].max(initial=0) > 255:
            raise InputError(path, "colour values outside 0–255")
        rgb = data[:, 3:] / 255.0
    return Cloud(data[:, :3], rgb)


def _fast_table(path: Path) -> np.ndarray | None:
    """numpy's C parser for a clean file (TLS exports have millions of rows); None if anything is odd."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # an empty file only warns
            data = np.loadtxt(path, dtype=np.float64, comments="#", ndmin=2, encoding="utf-8")
    except (ValueError, UserWarning, OSError, UnicodeDecodeError):
        return None
    if data.shape[1] not in (3, 6) or not np.all(np.isfinite(data)):
        return None
    return data


def _checked_table(path: Path) -> np.ndarray:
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
    return np.asarray(rows, dtype=np.float64).reshape(-1, width or 3)


def write_xyz(path: str | Path, cloud: Cloud) -> Path:
    """``x y z`` with 17 significant digits (lossless float64), plus ``r g b`` 0–255 when coloured."""
    if cloud.rgb is None:
        lines = [f"{x:.17g} {y:.17g} {z:.17g}" for x, y, z in cloud.xyz]
    else:
        rgb8 = np.clip(np.round(cloud.rgb.astype(np.float64) * 255), 0, 255).astype(int)
        lines = [f"{x:.17g} {y:.17g} {z:.17g} {r} {g} {b}"
                 for (x, y, z), (r, g, b) in zip(cloud.xyz, rgb8, strict=True)]
    return write_text(path, "".join(line + "\n" for line in lines))
