"""Geodetic (lat, lon, alt) <-> the swarm's local ENU ground frame, over a small area.

The map is a local equirectangular projection, as ArduPilot's ``Location`` does: north =
delta-latitude times the WGS84 meridian radius at the origin, east = delta-longitude times the
prime-vertical radius scaled by the cosine of the *mean* latitude of the point and the origin,
up = altitude difference (what a drone's altitude means, not the height above a tangent plane).
The pair is an exact inverse of each other (round trip to float precision) and keeps ground
distances to 1e-6 (relative) within 1 km of the origin, 4e-6 within 5 km. It is a map, not a
rigorous ECEF tangent plane: that one differs by the Earth's curvature, about d^2 tan(lat) / 2R
horizontally (5.5 cm at d = 1 km, lat 35 deg) and d^2 / 2R vertically (8 cm). ArduPilot itself
uses a sphere of radius 6378100 m, so its local NED positions differ from this frame by up to
~0.3 % of the distance.

``origin`` is ``(lat_deg, lon_deg, alt_m)`` as in ``handover.topology.Swarm.origin``. Inputs may
be floats or numpy arrays (broadcast together).
"""

from __future__ import annotations

import math

import numpy as np

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
_E2 = WGS84_F * (2.0 - WGS84_F)
# The east scale is cos(latitude): near a pole the plane degenerates.
MAX_ORIGIN_ABS_LAT_DEG = 89.0


def _radii_m(origin: tuple[float, float, float]) -> tuple[float, float]:
    """(meridian, prime-vertical) radii of curvature (m) at the origin, at its altitude."""
    lat0, _lon0, alt0 = origin
    if not (math.isfinite(lat0) and abs(lat0) <= MAX_ORIGIN_ABS_LAT_DEG):
        raise ValueError(f"origin latitude must be within +-{MAX_ORIGIN_ABS_LAT_DEG} deg, "
                         f"got {lat0!r}")
    s = math.sin(math.radians(lat0))
    w = math.sqrt(1.0 - _E2 * s * s)
    return WGS84_A_M * (1.0 - _E2) / w**3 + alt0, WGS84_A_M / w + alt0


def _wrap_deg(d: np.ndarray | float) -> np.ndarray | float:
    """Degrees wrapped to [-180, 180)."""
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


def geodetic_to_enu(lat_deg, lon_deg, alt_m, origin: tuple[float, float, float]):
    """``(x_east_m, y_north_m, up_m)`` of geodetic points (deg, deg, m) relative to ``origin``."""
    m_radius, n_radius = _radii_m(origin)
    lat0, lon0, alt0 = origin
    lat = np.asarray(lat_deg, dtype=float)
    mean_lat = np.radians((lat + lat0) / 2.0)
    y = np.radians(lat - lat0) * m_radius
    x = np.radians(_wrap_deg(np.asarray(lon_deg, dtype=float) - lon0)) * n_radius * np.cos(mean_lat)
    return x, y, np.asarray(alt_m, dtype=float) - alt0


def enu_to_geodetic(x_m, y_m, up_m, origin: tuple[float, float, float]):
    """``(lat_deg, lon_deg, alt_m)`` of ENU points (m) relative to ``origin``."""
    m_radius, n_radius = _radii_m(origin)
    lat0, lon0, alt0 = origin
    lat = lat0 + np.degrees(np.asarray(y_m, dtype=float) / m_radius)
    mean_lat = np.radians((lat + lat0) / 2.0)
    lon = _wrap_deg(lon0 + np.degrees(np.asarray(x_m, dtype=float) / (n_radius * np.cos(mean_lat))))
    return lat, lon, alt0 + np.asarray(up_m, dtype=float)


def bearing_deg(heading_rad):
    """Compass bearing (deg, 0 = north, clockwise) of an ENU heading (rad, ``atan2(dy, dx)``)."""
    return (90.0 - np.degrees(heading_rad)) % 360.0
