"""GNSS fixes: the :class:`GnssFixes` container (CSV and NMEA GGA/RMC readers live here)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
