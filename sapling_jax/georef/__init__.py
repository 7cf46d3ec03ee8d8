"""Level 3: GNSS geo-referencing of a SLAM map, ``T_E_M`` from fixes to Easting/Northing/Up.

``projection`` (lat/lon → metric frame, EPSG-tagged), ``associate`` (poses ↔ fixes by time),
``planar_fit`` (the paper's 2D fit, RANSAC and Huber refinement), ``fit`` (the stage's API).
"""

from .fit import GeorefConfig, GeorefResult, fit_session, fit_T_E_M
from .projection import Projection, make_projection, utm_epsg

__all__ = ["GeorefConfig", "GeorefResult", "Projection", "fit_T_E_M", "fit_session", "make_projection", "utm_epsg"]
