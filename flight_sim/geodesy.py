"""WGS-84 conversions: geodetic <-> ECEF <-> local NED about a reference point.

Plain floats and ``math``: these run every physics step, where small numpy arrays cost more than
they save.
"""

from __future__ import annotations

import math

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
_EP2 = (WGS84_A_M**2 - WGS84_B_M**2) / WGS84_B_M**2


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """Geodetic latitude/longitude (deg) and height above the ellipsoid (m) to ECEF (m)."""
    lat = math.radians(lat_deg)
    lon = math.radians(lon_deg)
    sin_lat = math.sin(lat)
    cos_lat = math.cos(lat)
    n_m = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    return (
        (n_m + alt_m) * cos_lat * math.cos(lon),
        (n_m + alt_m) * cos_lat * math.sin(lon),
        (n_m * (1.0 - WGS84_E2) + alt_m) * sin_lat,
    )


def ecef_to_geodetic(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """ECEF (m) to geodetic (deg, deg, m); Bowring's method, sub-millimetre near the surface."""
    lon = math.atan2(y_m, x_m)
    p_m = math.hypot(x_m, y_m)
    theta = math.atan2(z_m * WGS84_A_M, p_m * WGS84_B_M)
    sin_t = math.sin(theta)
    cos_t = math.cos(theta)
    lat = math.atan2(
        z_m + _EP2 * WGS84_B_M * sin_t**3,
        p_m - WGS84_E2 * WGS84_A_M * cos_t**3,
    )
    sin_lat = math.sin(lat)
    n_m = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    cos_lat = math.cos(lat)
    # Near the poles p/cos(lat) loses precision; use the polar radius there.
    alt_m = p_m / cos_lat - n_m if abs(cos_lat) > 1e-9 else abs(z_m) - WGS84_B_M
    return math.degrees(lat), math.degrees(lon), alt_m


class LocalFrame:
    """A local NED frame with its origin at a geodetic reference point (a vehicle's home)."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        self.lat_deg = lat_deg
        self.lon_deg = lon_deg
        self.alt_m = alt_m
        self._x0, self._y0, self._z0 = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        lat = math.radians(lat_deg)
        lon = math.radians(lon_deg)
        self._sl, self._cl = math.sin(lat), math.cos(lat)
        self._so, self._co = math.sin(lon), math.cos(lon)

    def ned_from_geodetic(
        self, lat_deg: float, lon_deg: float, alt_m: float
    ) -> tuple[float, float, float]:
        """Geodetic point -> (north_m, east_m, down_m) in this frame."""
        # geodetic_to_ecef() inlined (same operations in the same order, so bit-identical): this
        # runs once per vehicle per control tick, for the position loop and telemetry alike.
        lat = math.radians(lat_deg)
        lon = math.radians(lon_deg)
        sin_lat = math.sin(lat)
        cos_lat = math.cos(lat)
        n_m = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
        r_cos_lat = (n_m + alt_m) * cos_lat
        dx = r_cos_lat * math.cos(lon) - self._x0
        dy = r_cos_lat * math.sin(lon) - self._y0
        dz = (n_m * (1.0 - WGS84_E2) + alt_m) * sin_lat - self._z0
        sl, cl, so, co = self._sl, self._cl, self._so, self._co
        north_m = -sl * co * dx - sl * so * dy + cl * dz
        east_m = -so * dx + co * dy
        down_m = -(cl * co * dx + cl * so * dy + sl * dz)
        return north_m, east_m, down_m

    def geodetic_from_ned(
        self, north_m: float, east_m: float, down_m: float
    ) -> tuple[float, float, float]:
        """(north_m, east_m, down_m) in this frame -> geodetic (lat_deg, lon_deg, alt_m)."""
        sl, cl, so, co = self._sl, self._cl, self._so, self._co
        up_m = -down_m
        dx = -sl * co * north_m - so * east_m + cl * co * up_m
        dy = -sl * so * north_m + co * east_m + cl * so * up_m
        dz = cl * north_m + sl * up_m
        return ecef_to_geodetic(self._x0 + dx, self._y0 + dy, self._z0 + dz)
