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
# For LocalFrame.ned_from_geodetic, the hot path.
_ONE_MINUS_E2 = 1.0 - WGS84_E2
_RAD_PER_DEG = math.pi / 180.0  # CPython's math.radians multiplies by this very constant
_sin = math.sin
_cos = math.cos
_sqrt = math.sqrt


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
        sl, cl = math.sin(lat), math.cos(lat)
        so, co = math.sin(lon), math.cos(lon)
        # The ECEF -> NED rotation's products, formed once in the order ned_from_geodetic used
        # to form them per call (the same floats).
        self._neg_sl_co = -sl * co
        self._sl_so = sl * so
        self._cl = cl
        self._neg_so = -so
        self._co = co
        self._cl_co = cl * co
        self._cl_so = cl * so
        self._sl = sl

    def ned_from_geodetic(
        self, lat_deg: float, lon_deg: float, alt_m: float
    ) -> tuple[float, float, float]:
        """Geodetic point -> (north_m, east_m, down_m) in this frame (the per-tick hot path)."""
        # geodetic -> ECEF (exact closed form) and the ECEF -> NED rotation, in plain floats;
        # x * _RAD_PER_DEG is what math.radians computes, without the call
        lat = lat_deg * _RAD_PER_DEG
        lon = lon_deg * _RAD_PER_DEG
        sin_lat = _sin(lat)
        cos_lat = _cos(lat)
        n_m = WGS84_A_M / _sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
        r_cos_lat = (n_m + alt_m) * cos_lat
        dx = r_cos_lat * _cos(lon) - self._x0
        dy = r_cos_lat * _sin(lon) - self._y0
        dz = (n_m * _ONE_MINUS_E2 + alt_m) * sin_lat - self._z0
        north_m = self._neg_sl_co * dx - self._sl_so * dy + self._cl * dz
        east_m = self._neg_so * dx + self._co * dy
        down_m = -(self._cl_co * dx + self._cl_so * dy + self._sl * dz)
        return north_m, east_m, down_m

    def geodetic_from_ned(
        self, north_m: float, east_m: float, down_m: float
    ) -> tuple[float, float, float]:
        """(north_m, east_m, down_m) in this frame -> geodetic (lat_deg, lon_deg, alt_m)."""
        lat, lon, alt = pymap3d.ned2geodetic(
            north_m, east_m, down_m, self.lat_deg, self.lon_deg, self.alt_m, WGS84
        )
        return float(lat), float(lon), float(alt)
