"""Geodetic (latitude, longitude, altitude AMSL) ↔ the project's local NED frame about home.

A local-tangent-plane (equirectangular) projection with the WGS84 radii of curvature at home's latitude. Written
by hand (ten lines of numpy) rather than taking pyproj: the onboard path needs nothing more for flights of a few
hundred metres, and this keeps the Jetson's dependencies small.

Error of the flat-earth step against the exact WGS84 ENU transform, for a point ``d`` metres from home: the
plane ignores the earth's curvature, so ``down`` is off by about d² / (2 R) (0.8 mm at 100 m, 8 cm at 1 km) and
the horizontal position by about d² tan(lat) / R (under 2 mm at 100 m below 45° latitude). Over a 100 m flight the
conversion is good to about 1 cm — well inside RTK's own error; beyond a few kilometres use a proper geodesy
library. PX4 projects with an azimuthal-equidistant map about its EKF origin; within 100 m the two agree to the
same millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WGS84_A_M = 6378137.0
"""WGS84 semi-major axis."""
WGS84_E2 = 6.69437999014e-3
"""WGS84 first eccentricity squared."""


@dataclass(frozen=True)
class GeoPoint:
    """A geodetic position (WGS84)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    """Altitude above mean sea level, as PX4 reports it (``absolute_altitude_m``)."""


def _radii_m(lat_deg: float, alt_m: float) -> tuple[float, float]:
    """North and east metres per radian of latitude / longitude at ``lat_deg`` (meridian radius and the
    prime-vertical radius times cos(lat)), both at height ``alt_m``."""
    phi = np.radians(lat_deg)
    w = 1.0 - WGS84_E2 * np.sin(phi) ** 2
    r_meridian = WGS84_A_M * (1.0 - WGS84_E2) / w ** 1.5
    r_prime = WGS84_A_M / np.sqrt(w)
    return float(r_meridian + alt_m), float((r_prime + alt_m) * np.cos(phi))


def to_ned(lat_deg: np.ndarray | float, lon_deg: np.ndarray | float, alt_amsl_m: np.ndarray | float,
           home: GeoPoint) -> np.ndarray:
    """Local NED (m) of geodetic points about ``home``: shape (..., 3) for inputs of shape (...)."""
    rn, re = _radii_m(home.lat_deg, home.alt_amsl_m)
    dlat = np.radians(np.asarray(lat_deg, float) - home.lat_deg)
    dlon = np.radians((np.asarray(lon_deg, float) - home.lon_deg + 180.0) % 360.0 - 180.0)  # across ±180°
    down = home.alt_amsl_m - np.asarray(alt_amsl_m, float)
    return np.stack(np.broadcast_arrays(dlat * rn, dlon * re, down), axis=-1)


def to_geodetic(pos_ned_m: np.ndarray, home: GeoPoint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Latitude (deg), longitude (deg, wrapped to ±180) and altitude AMSL (m) of local NED points (..., 3)."""
    p = np.asarray(pos_ned_m, float)
    rn, re = _radii_m(home.lat_deg, home.alt_amsl_m)
    lat = home.lat_deg + np.degrees(p[..., 0] / rn)
    lon = (home.lon_deg + np.degrees(p[..., 1] / re) + 180.0) % 360.0 - 180.0
    return lat, lon, home.alt_amsl_m - p[..., 2]


def point_to_ned(point: GeoPoint, home: GeoPoint) -> np.ndarray:
    """Local NED (m, shape (3,)) of one geodetic point, e.g. an RTK goal."""
    return to_ned(point.lat_deg, point.lon_deg, point.alt_amsl_m, home)


def ned_to_point(pos_ned_m: np.ndarray, home: GeoPoint) -> GeoPoint:
    """The geodetic point of one local NED position (3,)."""
    lat, lon, alt = to_geodetic(np.asarray(pos_ned_m, float).reshape(3), home)
    return GeoPoint(float(lat), float(lon), float(alt))
