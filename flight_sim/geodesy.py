"""WGS-84 conversions: geodetic <-> ECEF <-> local NED about a reference point, on pymap3d.

pymap3d does the conversions (the same library as the controller side, `uavctl.mavlink.frames`,
so both sides share one definition; flight_sim imports it itself, never through uavctl). One
exception, for speed: `LocalFrame.ned_from_geodetic` runs once per vehicle per physics tick
(120 Hz × vehicles × sim speed, ~10 000 calls/s in `uavctl demo`), where pymap3d's numpy path
costs ~30 µs a call against ~2 µs for the closed form inlined here. That forward conversion is
exact (no iteration, no approximation), and tests/test_geodesy_agreement.py checks it against
pymap3d to the micrometre over every scenario area.
"""

from __future__ import annotations

import math

import pymap3d

WGS84 = pymap3d.Ellipsoid.from_name("wgs84")
WGS84_A_M = float(WGS84.semimajor_axis)
WGS84_B_M = float(WGS84.semiminor_axis)
WGS84_F = float(WGS84.flattening)
WGS84_E2 = float(WGS84.eccentricity) ** 2


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """Geodetic latitude/longitude (deg) and height above the ellipsoid (m) to ECEF (m)."""
    x, y, z = pymap3d.geodetic2ecef(lat_deg, lon_deg, alt_m, WGS84)
    return float(x), float(y), float(z)


def ecef_to_geodetic(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """ECEF (m) to geodetic (deg, deg, m) (pymap3d: closed form, sub-millimetre)."""
    lat, lon, alt = pymap3d.ecef2geodetic(x_m, y_m, z_m, WGS84)
    return float(lat), float(lon), float(alt)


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
        """Geodetic point -> (north_m, east_m, down_m) in this frame (the per-tick hot path)."""
        # geodetic -> ECEF (exact closed form) and the ECEF -> NED rotation, in plain floats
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
        lat, lon, alt = pymap3d.ned2geodetic(
            north_m, east_m, down_m, self.lat_deg, self.lon_deg, self.alt_m, WGS84
        )
        return float(lat), float(lon), float(alt)
