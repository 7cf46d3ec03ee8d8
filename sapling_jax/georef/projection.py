"""Project WGS84 fixes to a metric Earth frame ``E`` (Easting, Northing, Up) with pyproj.

Either UTM (zone chosen from the fixes, or a given EPSG code) or a local ENU tangent plane at a
given origin. Every transformer is built with ``always_xy=True`` (lon, lat order), and the EPSG
code travels with the result: for ENU the code is that of the geodetic datum (EPSG:4979) and the
tangent-plane origin is kept beside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pyproj import CRS, Transformer

WGS84_3D = 4979  # geographic lat/lon/ellipsoidal height


def utm_epsg(lat_deg: float, lon_deg: float) -> int:
    """EPSG code of the WGS84 UTM zone containing (lat, lon) (326zz north, 327zz south).

    Includes the Norway (32V) and Svalbard (31X–37X) exceptions of the UTM grid.
    """
    zone = int(np.floor((lon_deg + 180.0) / 6.0)) % 60 + 1
    if 56.0 <= lat_deg < 64.0 and 3.0 <= lon_deg < 12.0:
        zone = 32
    if 72.0 <= lat_deg < 84.0 and 0.0 <= lon_deg < 42.0:
        zone = 31 if lon_deg < 9 else 33 if lon_deg < 21 else 35 if lon_deg < 33 else 37
    return (32600 if lat_deg >= 0 else 32700) + zone


@dataclass
class Projection:
    """lat/lon/alt ↔ metric ``E`` coordinates.

    Attributes:
        epsg: EPSG code of ``E`` (UTM zone), or 4979 for a local ENU plane (then ``enu_origin`` is set).
        name: human-readable CRS name.
        enu_origin: (lat, lon, alt) of the ENU tangent point, or None for UTM.
    """

    epsg: int
    name: str
    enu_origin: tuple[float, float, float] | None = None
    _fwd: Transformer = field(repr=False, default=None)  # type: ignore[assignment]

    @property
    def kind(self) -> str:
        return "enu" if self.enu_origin is not None else "utm"

    def forward(self, lat_deg, lon_deg, alt_m) -> np.ndarray:
        """(N, 3) ``E`` coordinates (Easting, Northing, Up) of the fixes."""
        x, y, z = self._fwd.transform(np.asarray(lon_deg, np.float64), np.asarray(lat_deg, np.float64),
                                      np.asarray(alt_m, np.float64))
        return np.stack([x, y, z], axis=-1)

    def inverse(self, xyz_E: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lat, lon, alt) of ``E`` coordinates (N, 3)."""
        xyz_E = np.asarray(xyz_E, np.float64).reshape(-1, 3)
        lon, lat, alt = self._fwd.transform(xyz_E[:, 0], xyz_E[:, 1], xyz_E[:, 2], direction="INVERSE")
        return np.asarray(lat), np.asarray(lon), np.asarray(alt)

    def describe(self) -> dict:
        """JSON description: ``epsg``, ``crs`` name, ``kind`` and the ENU origin if any."""
        out = {"epsg": self.epsg, "crs": self.name, "kind": self.kind}
        if self.enu_origin is not None:
            out["enu_origin_lat_lon_alt"] = list(self.enu_origin)
        return out


def make_projection(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray | None = None,
                    epsg: int | str | None = None) -> Projection:
    """The projection for a set of fixes.

    Args:
        epsg: None → UTM zone of the fixes' median position; an int → that projected CRS;
            ``"enu"`` → local ENU tangent plane at the median fix (height = median altitude).
    """
    lat_deg, lon_deg = np.asarray(lat_deg, np.float64), np.asarray(lon_deg, np.float64)
    lat0, lon0 = float(np.median(lat_deg)), float(np.median(lon_deg))
    if isinstance(epsg, str) and epsg.lower() == "enu":
        h0 = 0.0 if alt_m is None else float(np.median(alt_m))
        # PROJ's internal order is (lon, lat), which is what always_xy callers pass.
        fwd = Transformer.from_pipeline(
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0!r} +lon_0={lon0!r} +h_0={h0!r}")
        return Projection(WGS84_3D, f"local ENU at ({lat0:.7f}, {lon0:.7f}, {h0:.2f})", (lat0, lon0, h0), fwd)
    code = utm_epsg(lat0, lon0) if epsg is None else int(epsg)
    crs = CRS.from_epsg(code)
    if not crs.is_projected:
        raise ValueError(f"EPSG:{code} ({crs.name}) is not a projected CRS in metres")
    fwd = Transformer.from_crs(CRS.from_epsg(WGS84_3D), crs.to_3d(), always_xy=True)
    return Projection(code, crs.name, None, fwd)
