"""The plot's Earth anchor: W (local, metres, x east / y north on the UTM grid, z up) → E (UTM E, N, Up).

``T_E_W`` is a translation by the UTM coordinates of the origin (W is grid-aligned, so no rotation);
geodetic latitude/longitude come from the projection ``E → WGS84`` (pyproj, ``always_xy=True``) and the
ellipsoidal height is ``alt_origin + Up``. Default origin: Wytham Woods, Oxfordshire (EPSG:32630).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pyproj import Transformer

WYTHAM_WOODS = (51.7733, -1.3380, 120.0)


def utm_epsg(lat_deg: float, lon_deg: float) -> int:
    """WGS84 / UTM zone EPSG code (326zz north, 327zz south) of a position."""
    zone = int(np.floor((lon_deg + 180.0) / 6.0)) % 60 + 1
    return (32600 if lat_deg >= 0 else 32700) + zone


@dataclass
class EarthAnchor:
    origin_lat_lon_alt: tuple[float, float, float]
    epsg: int
    T_E_W: np.ndarray

    def to_lla(self, p_W: np.ndarray) -> np.ndarray:
        """(..., 3) W points → (..., 3) latitude, longitude (degrees), ellipsoidal height (m)."""
        p_E = np.asarray(p_W) @ self.T_E_W[:3, :3].T + self.T_E_W[:3, 3]
        lon, lat = _to_geo(self.epsg).transform(p_E[..., 0], p_E[..., 1])
        return np.stack([lat, lon, self.origin_lat_lon_alt[2] + p_E[..., 2] - self.T_E_W[2, 3]], -1)

    def from_lla(self, lla: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_lla`."""
        lla = np.asarray(lla, np.float64)
        e, n = _from_geo(self.epsg).transform(lla[..., 1], lla[..., 0])
        p_E = np.stack([e, n, lla[..., 2] - self.origin_lat_lon_alt[2] + self.T_E_W[2, 3]], -1)
        T_W_E = np.linalg.inv(self.T_E_W)
        return p_E @ T_W_E[:3, :3].T + T_W_E[:3, 3]


def _to_geo(epsg: int) -> Transformer:
    return Transformer.from_crs(f"EPSG:{epsg}", "EPSG:4326", always_xy=True)


def _from_geo(epsg: int) -> Transformer:
    return Transformer.from_crs("EPSG:4326", f"EPSG:{epsg}", always_xy=True)


def earth_anchor(lat_deg: float, lon_deg: float, alt_m: float, epsg: int | None = None) -> EarthAnchor:
    """Anchor W's origin at a geodetic position; E's Up is the ellipsoidal height (``T_E_W[2,3] = alt``)."""
    epsg = utm_epsg(lat_deg, lon_deg) if epsg is None else int(epsg)
    e, n = _from_geo(epsg).transform(lon_deg, lat_deg)
    T = np.eye(4)
    T[:3, 3] = [e, n, alt_m]
    return EarthAnchor((float(lat_deg), float(lon_deg), float(alt_m)), epsg, T)
