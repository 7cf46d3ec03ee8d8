"""Line-oriented text input: every problem becomes an :class:`InputError` naming file and line."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .errors import InputError

INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def read_text(path: str | Path) -> str:
    """The whole file as text; a missing, unreadable or non-UTF-8 file is an :class:`InputError`."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found" if not path.exists() else "not a regular file")
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise InputError(path, f"not UTF-8 text ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise InputError(path, f"cannot read: {e.strerror}") from None


def data_lines(path: str | Path, comment: str = "#") -> Iterator[tuple[int, str]]:
    """(1-based line number, stripped line) for every non-blank, non-comment line."""
    for lineno, raw in enumerate(read_text(path).splitlines(), start=1):
        line = raw.strip()
        if line and not line.startswith(comment):
            yield lineno, line


def split_row(line: str, sep: str | None = None) -> list[str]:
    """Tokens of a row split on ``sep`` (commas) or on whitespace when ``sep`` is None."""
    if sep is None:
        return line.split()
    return [tok.strip() for tok in line.split(sep)]


def parse_float(token: str, path, lineno: int, what: str = "value") -> float:
    """A finite float; NaN, inf and non-numbers are rejected."""
    try:
        x = float(token)
    except ValueError:
        raise InputError(path, f"{what} {token!r} is not a number", lineno) from None
    if not math.isfinite(x):
        raise InputError(path, f"{what} {token!r} is not finite", lineno)
    return x


def parse_int(token: str, path, lineno: int, what: str = "value") -> int:
    """A decimal integer (no fraction, no exponent)."""
    t = token.strip()
    body = t[1:] if t[:1] in "+-" else t
    if not body.isdigit() or not body.isascii():
        raise InputError(path, f"{what} {token!r} is not an integer", lineno)
    value = int(t)
    if not INT64_MIN <= value <= INT64_MAX:
        raise InputError(path, f"{what} {token!r} does not fit in 64 bits", lineno)
    return value


def expect_columns(tokens: list[str], n: int, path, lineno: int, what: str = "row") -> None:
    if len(tokens) != n:
        raise InputError(path, f"{what} has {len(tokens)} columns, expected {n}", lineno)


def parse_number_rows(path, lines: list[str], linenos, ncols: int, what: str = "row",
                      allow_nan: bool = False) -> np.ndarray:
    """(len(lines), ncols) float64 from whitespace-separated rows; errors name the line.

    ``linenos`` is the first row's line number (rows consecutive) or one number per row. Values must be
    finite (NaN allowed with ``allow_nan``: PCD marks invalid points so). One vectorised parse when every
    row is clean; otherwise a row-by-row pass finds the bad line.
    """
    linenos = np.arange(linenos, linenos + len(lines)) if np.isscalar(linenos) else np.asarray(linenos)
    counts = np.fromiter((len(line.split()) for line in lines), dtype=np.int64, count=len(lines))
    bad = np.flatnonzero(counts != ncols)
    if len(bad):
        k = int(bad[0])
        raise InputError(path, f"{what} has {counts[k]} values, expected {ncols}", int(linenos[k]))
    try:
        vals = np.array(" ".join(lines).split(), dtype=np.float64).reshape(len(lines), ncols)
    except ValueError:
        vals = None
    if vals is not None and np.all(np.isfinite(vals) | (allow_nan & np.isnan(vals))):
        return vals
    for k, line in enumerate(lines):
        for tok in line.split():
            if not (allow_nan and tok.lower() == "nan"):
                parse_float(tok, path, int(linenos[k]))
    raise AssertionError("unreachable: a bad value was expected")  # pragma: no cover


def cast_column(path, values: np.ndarray, dtype: np.dtype, linenos, what: str) -> np.ndarray:
    """Float column → ``dtype``; integer types need integral values within their range."""
    dtype = np.dtype(dtype)
    if dtype.kind == "f":
        return values.astype(dtype)
    info = np.iinfo(dtype)
    bad = np.flatnonzero((values != np.round(values)) | (values < info.min) | (values > info.max))
    if len(bad):
        k = int(bad[0])
        line = linenos + k if np.isscalar(linenos) else int(linenos[k])
        raise InputError(path, f"{what} value {values[k]:g} is not a {dtype} integer", line)
    return values.astype(dtype)
