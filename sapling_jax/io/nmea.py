"""NMEA 0183 GGA + RMC logs → :class:`GnssFixes` (UTC stamps, ``alt_ref="msl"``).

GGA gives position, fix quality and altitude above mean sea level (the geoid separation goes to
``meta["geoid_sep_m"]``: ellipsoidal height = alt + separation); its time has no date, which comes
from the RMC of the same epoch (or the latest one before it, rolling over midnight). Every sentence's
checksum (XOR of the bytes between ``$`` and ``*``) is verified; lines may carry a logger prefix or
suffix (Android's ``NMEA,$GPGGA,…*63,<unix ms>``). Other sentence types are checked and skipped.
"""

from __future__ import annotations

import bisect
import calendar
import re
from pathlib import Path

import numpy as np

from .errors import InputError
from .gnss import GnssFixes
from .text import read_text

_SENTENCE = re.compile(r"\$([A-Z]{2})([A-Z]{3}),([^$*]*)\*([0-9A-Fa-f]{2})")
_TIME = re.compile(r"^(\d{2})(\d{2})(\d{2})(?:\.(\d{1,9}))?$")
DAY_NS = 86_400 * 1_000_000_000


def nmea_checksum(body: str) -> int:
    """XOR of the characters between ``$`` and ``*``."""
    c = 0
    for ch in body.encode("ascii", errors="replace"):
        c ^= ch
    return c


def _time_of_day_ns(s: str, path, lineno: int) -> int:
    m = _TIME.match(s)
    if not m or int(m.group(1)) > 23 or int(m.group(2)) > 59 or int(m.group(3)) > 60:
        raise InputError(path, f"bad UTC time {s!r}", lineno)
    h, mi, sec = int(m.group(1)), int(m.group(2)), int(m.group(3))
    return ((h * 60 + mi) * 60 + sec) * 1_000_000_000 + int((m.group(4) or "").ljust(9, "0"))


def _angle(value: str, hemi: str, deg_digits: int, path, lineno: int) -> float:
    """``ddmm.mmmm``/``dddmm.mmmm`` plus hemisphere → signed degrees."""
    pos, neg = ("N", "S") if deg_digits == 2 else ("E", "W")
    if hemi not in (pos, neg) or not re.fullmatch(rf"\d{{{deg_digits}}}\d{{2}}(\.\d+)?", value):
        raise InputError(path, f"bad coordinate {value!r},{hemi!r}", lineno)
    deg = int(value[:deg_digits]) + float(value[deg_digits:]) / 60.0
    if float(value[deg_digits:]) >= 60 or deg > (90 if deg_digits == 2 else 180):
        raise InputError(path, f"coordinate {value!r} out of range", lineno)
    return -deg if hemi == neg else deg


def _float(s: str, path, lineno: int, what: str) -> float:
    try:
        x = float(s)
    except ValueError:
        raise InputError(path, f"bad {what} {s!r}", lineno) from None
    if not np.isfinite(x):
        raise InputError(path, f"{what} {s!r} is not finite", lineno)
    return x


def _date_ns(s: str, path, lineno: int) -> int:
    """RMC ``ddmmyy`` → ns of that UTC midnight (years 80–99 are 19xx, as in NMEA practice)."""
    if not re.fullmatch(r"\d{6}", s):
        raise InputError(path, f"bad RMC date {s!r}", lineno)
    d, mo, y = int(s[:2]), int(s[2:4]), int(s[4:])
    y += 1900 if y >= 80 else 2000
    if not (1 <= mo <= 12 and 1 <= d <= calendar.monthrange(y, mo)[1]):
        raise InputError(path, f"bad RMC date {s!r}", lineno)
    return calendar.timegm((y, mo, d, 0, 0, 0)) * 1_000_000_000


def read_nmea(path: str | Path) -> GnssFixes:
    """Valid GGA fixes (quality > 0) with dates from RMC; stamps are UTC Unix ns."""
    path = Path(path)
    gga, dates = [], []  # gga: (lineno, tod_ns, lat, lon, alt, sep, quality, hdop, n_sat); dates: (idx, tod, midnight)
    for lineno, raw in enumerate(read_text(path).splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        m = _SENTENCE.search(line)
        if m is None:
            raise InputError(path, "no NMEA sentence ($…*hh) on this line", lineno)
        body = line[m.start() + 1:m.start(4) - 1]
        if nmea_checksum(body) != int(m.group(4), 16):
            raise InputError(path, f"checksum mismatch: computed {nmea_checksum(body):02X}, "
                                   f"sentence says {m.group(4).upper()}", lineno)
        kind, f = m.group(2), m.group(3).split(",")
        if kind == "GGA":
            if len(f) < 14:
                raise InputError(path, f"GGA has {len(f)} fields, expected 14", lineno)
            if not f[5] or int(_float(f[5], path, lineno, "fix quality")) == 0 or not f[1]:
                continue  # no fix at this epoch
            gga.append((lineno, _time_of_day_ns(f[0], path, lineno), _angle(f[1], f[2], 2, path, lineno),
                        _angle(f[3], f[4], 3, path, lineno), _float(f[8], path, lineno, "altitude"),
                        _float(f[10], path, lineno, "geoid separation") if f[10] else 0.0,
                        int(_float(f[5], path, lineno, "fix quality")),
                        _float(f[7], path, lineno, "HDOP") if f[7] else np.nan,
                        int(_float(f[6], path, lineno, "satellite count")) if f[6] else 0))
        elif kind == "RMC":
            if len(f) < 11:
                raise InputError(path, f"RMC has {len(f)} fields, expected at least 11", lineno)
            if f[0] and f[8]:
                dates.append((len(gga), _time_of_day_ns(f[0], path, lineno), _date_ns(f[8], path, lineno)))
    if not gga:
        raise InputError(path, "no GGA sentence with a valid fix")
    if not dates:
        raise InputError(path, "no RMC sentence gives the date of the GGA fixes")
    t_ns = []
    seen_at = [d[0] for d in dates]  # non-decreasing: dates were appended in file order
    for k, (_, tod, *_rest) in enumerate(gga):
        # the RMC of the same epoch (just before or after this GGA), else the latest RMC before it
        lo, hi = bisect.bisect_left(seen_at, k), bisect.bisect_right(seen_at, k + 1)
        same = [d for d in dates[lo:hi] if d[1] == tod]
        before = bisect.bisect_right(seen_at, k) - 1
        _, rmc_tod, midnight = same[0] if same else dates[max(before, 0)]
        if not same and tod < rmc_tod - DAY_NS // 2:
            midnight += DAY_NS  # this GGA is past midnight of the RMC's date
        elif not same and tod > rmc_tod + DAY_NS // 2:
            midnight -= DAY_NS
        t_ns.append(midnight + tod)
    t = np.asarray(t_ns, dtype=np.int64)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if len(bad):
        raise InputError(path, "GGA epochs are not strictly increasing", gga[bad[0] + 1][0])
    a = np.asarray([g[1:] for g in gga], dtype=np.float64)
    return GnssFixes(t, a[:, 1], a[:, 2], a[:, 3], None, a[:, 5].astype(np.int32), "msl",
                     {"source": str(path), "geoid_sep_m": a[:, 4], "hdop": a[:, 6], "n_sat": a[:, 7].astype(int)})
