"""GNSS files by extension: our ``gnss.csv`` or an NMEA log."""

from __future__ import annotations

from pathlib import Path

from .gnss import GnssFixes, read_gnss_csv
from .nmea import read_nmea


def read_gnss(path: str | Path) -> GnssFixes:
    """``.csv`` → :func:`read_gnss_csv`; anything else (``.nmea``, ``.txt``, ``.log``) → :func:`read_nmea`."""
    path = Path(path)
    return read_gnss_csv(path) if path.suffix.lower() == ".csv" else read_nmea(path)
