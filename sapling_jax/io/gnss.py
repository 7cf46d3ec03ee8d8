"""GNSS fixes: the :class:`GnssFixes` container (CSV and NMEA GGA/RMC readers live here)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .atomic import write_text
from .errors import InputError
from .stamps import sec_nsec_to_ns
from .text import expect_columns, parse_float, parse_int, read_text, split_row


@dataclass
class GnssFixes:
    """Geodetic fixes on the SLAM clock.

    Attributes:
        t_ns: (N,) int64 stamps.
        lat_deg, lon_deg: (N,) WGS84 degrees.
        alt_m: (N,) altitude in metres; ``alt_ref`` says above what (``"ellipsoid"`` or ``"msl"``:
            NMEA GGA is above mean sea level, NavSatFix above the ellipsoid).
        cov_enu: optional (N, 3, 3) position covariance (m²) in East/North/Up.
        quality: optional (N,) int fix quality (NMEA GGA: 0 invalid, 1 GPS, 2 DGPS, 4 RTK fixed, 5 float).
    """

    t_ns: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    cov_enu: np.ndarray | None = None
    quality: np.ndarray | None = None
    alt_ref: str = "ellipsoid"
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64).reshape(-1)
        n = len(self.t_ns)
        self.lat_deg = np.asarray(self.lat_deg, dtype=np.float64).reshape(n)
        self.lon_deg = np.asarray(self.lon_deg, dtype=np.float64).reshape(n)
        self.alt_m = np.asarray(self.alt_m, dtype=np.float64).reshape(n)
        if self.cov_enu is not None:
            self.cov_enu = np.asarray(self.cov_enu, dtype=np.float64).reshape(n, 3, 3)
        if self.quality is not None:
            self.quality = np.asarray(self.quality, dtype=np.int32).reshape(n)

    def __len__(self) -> int:
        return len(self.t_ns)

    def subset(self, index) -> GnssFixes:
        pick = lambda a: None if a is None else a[index]  # noqa: E731
        return GnssFixes(self.t_ns[index], self.lat_deg[index], self.lon_deg[index], self.alt_m[index],
                         pick(self.cov_enu), pick(self.quality), self.alt_ref, dict(self.meta))


# ---------------------------------------------------------------------------------------------------------
# gnss.csv: a header row naming the columns, then one fix per row. Required: ``time_ns`` (or ``sec, nsec``),
# ``lat_deg, lon_deg, alt_m``; optional ``quality`` and the ENU covariance ``cov_ee, cov_en, cov_eu, cov_nn,
# cov_nu, cov_uu`` (m²). A comment line ``# alt_ref: msl`` says what the altitude is above (default ellipsoid).

CSV_COLUMNS = ("time_ns", "lat_deg", "lon_deg", "alt_m")
COV_COLUMNS = ("cov_ee", "cov_en", "cov_eu", "cov_nn", "cov_nu", "cov_uu")
_ALIASES = {"t_ns": "time_ns", "stamp_ns": "time_ns", "lat": "lat_deg", "latitude": "lat_deg",
            "lon": "lon_deg", "longitude": "lon_deg", "alt": "alt_m", "altitude": "alt_m", "fix_quality": "quality"}
_ALT_REFS = ("ellipsoid", "msl")


def read_gnss_csv(path: str | Path) -> GnssFixes:
    """Read ``gnss.csv`` (columns named by its header row; see the module notes)."""
    header, alt_ref, rows = None, "ellipsoid", []
    for lineno, raw in enumerate(read_text(path).splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            key, _, val = line.lstrip("#").partition(":")
            if key.strip() == "alt_ref":
                alt_ref = val.strip()
                if alt_ref not in _ALT_REFS:
                    raise InputError(path, f"alt_ref {alt_ref!r} is not one of {_ALT_REFS}", lineno)
            continue
        tok = split_row(line, ",")
        if header is None:
            header = [_ALIASES.get(t.lower(), t.lower()) for t in tok]
            has_time = "time_ns" in header or ("sec" in header and "nsec" in header)
            missing = [c for c in CSV_COLUMNS[1:] if c not in header] + ([] if has_time else ["time_ns"])
            if missing:
                raise InputError(path, f"header lacks column(s) {', '.join(missing)}", lineno)
            cov = [c for c in COV_COLUMNS if c in header]
            if cov and len(cov) != 6:
                raise InputError(path, f"covariance needs all of {', '.join(COV_COLUMNS)}", lineno)
            continue
        expect_columns(tok, len(header), path, lineno)
        rows.append((lineno, dict(zip(header, tok, strict=True))))
    if header is None:
        raise InputError(path, "no header row")
    t_ns, lat, lon, alt, quality, cov = [], [], [], [], [], []
    for lineno, r in rows:
        if "time_ns" in r:
            t_ns.append(parse_int(r["time_ns"], path, lineno, "time_ns"))
        else:
            try:
                t_ns.append(sec_nsec_to_ns(parse_int(r["sec"], path, lineno, "sec"),
                                           parse_int(r["nsec"], path, lineno, "nsec")))
            except ValueError as e:
                raise InputError(path, str(e), lineno) from None
        la = parse_float(r["lat_deg"], path, lineno, "lat_deg")
        lo = parse_float(r["lon_deg"], path, lineno, "lon_deg")
        if not (-90 <= la <= 90 and -180 <= lo <= 180):
            raise InputError(path, f"latitude/longitude ({la}, {lo}) out of range", lineno)
        lat.append(la)
        lon.append(lo)
        alt.append(parse_float(r["alt_m"], path, lineno, "alt_m"))
        if "quality" in r:
            quality.append(parse_int(r["quality"], path, lineno, "quality"))
        if "cov_ee" in r:
            ee, en, eu, nn, nu, uu = (parse_float(r[c], path, lineno, c) for c in COV_COLUMNS)
            C = np.array([[ee, en, eu], [en, nn, nu], [eu, nu, uu]])
            if np.linalg.eigvalsh(C).min() < -1e-12 * max(1.0, abs(C).max()):
                raise InputError(path, "covariance is not positive semi-definite", lineno)
            cov.append(C)
    t = np.asarray(t_ns, dtype=np.int64)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if len(bad):
        raise InputError(path, "timestamps are not strictly increasing", rows[bad[0] + 1][0])
    return GnssFixes(t, lat, lon, alt, np.asarray(cov) if cov else None, quality if quality else None, alt_ref,
                     {"source": str(path)})


def write_gnss_csv(path: str | Path, fixes: GnssFixes) -> Path:
    """Write ``gnss.csv`` (atomic): exact int64 stamps, floats with 17 significant digits (lossless)."""
    cols = list(CSV_COLUMNS) + (["quality"] if fixes.quality is not None else [])
    cols += list(COV_COLUMNS) if fixes.cov_enu is not None else []
    lines = [f"# alt_ref: {fixes.alt_ref}", ",".join(cols)]
    iu = np.triu_indices(3)
    for k in range(len(fixes)):
        row = [str(int(fixes.t_ns[k]))] + [f"{v:.17g}" for v in (fixes.lat_deg[k], fixes.lon_deg[k], fixes.alt_m[k])]
        if fixes.quality is not None:
            row.append(str(int(fixes.quality[k])))
        if fixes.cov_enu is not None:
            row += [f"{v:.17g}" for v in fixes.cov_enu[k][iu]]
        lines.append(",".join(row))
    return write_text(path, "\n".join(lines) + "\n")

