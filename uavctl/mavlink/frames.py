"""Coordinate frames: WGS-84 geodetic <-> ECEF <-> local NED, and scenario x/y <-> vehicle NED.

Conventions (used by every function here):

- Geodetic: latitude/longitude in degrees, altitude in metres. MAVLink reports altitudes above mean
  sea level (AMSL); we treat them as heights over the WGS-84 ellipsoid. The geoid undulation is
  nearly constant over an area of a few km, so it cancels out of every *relative* position here.
- ECEF: WGS-84 earth-centred, earth-fixed, metres.
- Local NED: north, east, down in metres in the tangent plane at a reference point (exact
  ECEF rotation, not a flat-earth or flat-sphere approximation; the latter is tens of cm off at
  300 m). This is the frame of a vehicle's LOCAL_POSITION_NED, whose origin is the point the
  vehicle's local position is zero at (normally its home; see `HomePosition`).
- Scenario frame: the area's (0, 0) corner is the geodetic origin; x = east, y = north,
  height = up, in metres, in the tangent plane at that origin (an ENU frame). A vehicle's local
  NED frame and the scenario frame are related by a rigid transform (rotation + translation),
  built from the vehicle's home position by `ScenarioFrame.vehicle_frame(home)`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

# pymap3d does the WGS-84 conversions, as on the vehicle side (flight_sim/geodesy.py): one
# definition for both; tests/mavlink/test_geodesy_agreement.py checks they agree to the mm.
WGS84 = pymap3d.Ellipsoid.from_name("wgs84")
WGS84_A_M = float(WGS84.semimajor_axis)  # semi-major axis
WGS84_B_M = float(WGS84.semiminor_axis)  # semi-minor axis
WGS84_F = float(WGS84.flattening)  # flattening
WGS84_E2 = float(WGS84.eccentricity) ** 2  # first eccentricity squared


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    """WGS-84 geodetic -> ECEF; returns array (3,) in metres."""
    return np.array(pymap3d.geodetic2ecef(lat_deg, lon_deg, alt_m, WGS84), dtype=float)


def ecef_to_geodetic(ecef_m: np.ndarray) -> tuple[float, float, float]:
    """ECEF (3,) in metres -> WGS-84 (lat_deg, lon_deg, alt_m) (pymap3d, sub-millimetre)."""
    x, y, z = (float(v) for v in ecef_m)
    lat, lon, alt = pymap3d.ecef2geodetic(x, y, z, WGS84)
    return float(lat), float(lon), float(alt)


def ecef_to_ned_rotation(lat_deg: float, lon_deg: float) -> np.ndarray:
    """Rotation matrix (3, 3) taking ECEF vectors to NED at the given point."""
    lat = math.radians(lat_deg)
    lon = math.radians(lon_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    return np.array(
        [
            [-sl * co, -sl * so, cl],
            [-so, co, 0.0],
            [-cl * co, -cl * so, -sl],
        ]
    )


class LocalNedFrame:
    """Tangent-plane NED frame about a geodetic reference point (lat_deg, lon_deg, alt_m)."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        self.lat_deg = lat_deg
        self.lon_deg = lon_deg
        self.alt_m = alt_m
        self.origin_ecef_m = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        self.rotation = ecef_to_ned_rotation(lat_deg, lon_deg)  # ECEF -> NED

    def ecef_to_ned(self, ecef_m: np.ndarray) -> np.ndarray:
        return self.rotation @ (np.asarray(ecef_m, dtype=float) - self.origin_ecef_m)

    def ned_to_ecef(self, ned_m: np.ndarray) -> np.ndarray:
        return self.origin_ecef_m + self.rotation.T @ np.asarray(ned_m, dtype=float)

    def geodetic_to_ned(
        self, lat_deg: float, lon_deg: float, alt_m: float
    ) -> tuple[float, float, float]:
        n, e, d = self.ecef_to_ned(geodetic_to_ecef(lat_deg, lon_deg, alt_m))
        return float(n), float(e), float(d)

    def ned_to_geodetic(
        self, north_m: float, east_m: float, down_m: float
    ) -> tuple[float, float, float]:
        return ecef_to_geodetic(self.ned_to_ecef(np.array([north_m, east_m, down_m])))


@dataclass(frozen=True)
class HomePosition:
    """A vehicle's HOME_POSITION: geodetic home and where home lies in its local NED frame.

    `x_m, y_m, z_m` are home's local NED coordinates (north, east, down). PX4 and ArduPilot put
    the local origin at the EKF origin, which is usually but not always home; the offset lets
    `local_origin()` recover the exact geodetic point where LOCAL_POSITION_NED is zero.
    """

    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0

    def local_origin(self) -> tuple[float, float, float]:
        """Geodetic (lat_deg, lon_deg, alt_m) of the vehicle's local NED origin."""
        offset = np.array([self.x_m, self.y_m, self.z_m])
        home_ecef = geodetic_to_ecef(self.lat_deg, self.lon_deg, self.alt_msl_m)
        if not offset.any():
            return self.lat_deg, self.lon_deg, self.alt_msl_m
        # origin = home - R_origin^T @ offset; R_origin is unknown until the origin is, so start
        # from R_home (the two differ by offset/earth-radius radians) and refine twice.
        rotation = ecef_to_ned_rotation(self.lat_deg, self.lon_deg)
        origin = home_ecef - rotation.T @ offset
        for _ in range(2):
            lat, lon, _alt = ecef_to_geodetic(origin)
            rotation = ecef_to_ned_rotation(lat, lon)
            origin = home_ecef - rotation.T @ offset
        return ecef_to_geodetic(origin)


class VehicleFrame:
    """Rigid transform between one vehicle's local NED frame and the scenario (x, y, height) frame.

    Build it with `ScenarioFrame.vehicle_frame(home)`. Exact for any separation (both frames are
    tangent planes, related through ECEF).
    """

    def __init__(self, scenario: ScenarioFrame, home: HomePosition) -> None:
        self.home = home
        origin = LocalNedFrame(*home.local_origin())
        # scenario_ned = R_s @ (ecef - o_s),  ecef = o_v + R_v^T @ vehicle_ned
        self._rotation = scenario.ned.rotation @ origin.rotation.T  # vehicle NED -> scenario NED
        self._translation_m = scenario.ned.rotation @ (
            origin.origin_ecef_m - scenario.ned.origin_ecef_m
        )

    @property
    def origin_xyz_m(self) -> tuple[float, float, float]:
        """Scenario (x_m, y_m, height_m) of the vehicle's local NED origin (the home offset)."""
        return self.ned_to_xyz(0.0, 0.0, 0.0)

    def ned_to_xyz(
        self, north_m: float, east_m: float, down_m: float
    ) -> tuple[float, float, float]:
        """Vehicle local NED -> scenario (x_m = east, y_m = north, height_m = up)."""
        n, e, d = self._rotation @ np.array([north_m, east_m, down_m]) + self._translation_m
        return float(e), float(n), float(-d)

    def xyz_to_ned(self, x_m: float, y_m: float, height_m: float) -> tuple[float, float, float]:
        """Scenario (x_m, y_m, height_m) -> vehicle local NED (north_m, east_m, down_m)."""
        scenario_ned = np.array([y_m, x_m, -height_m])
        n, e, d = self._rotation.T @ (scenario_ned - self._translation_m)
        return float(n), float(e), float(d)


class ScenarioFrame:
    """A scenario's x/y frame: origin = geodetic (0, 0) corner of the area; x = east, y = north,
    height = up (metres, tangent plane at the origin)."""

    def __init__(self, origin_lat_deg: float, origin_lon_deg: float, origin_alt_m: float) -> None:
        self.ned = LocalNedFrame(origin_lat_deg, origin_lon_deg, origin_alt_m)

    def xy_to_geodetic(
        self, x_m: float, y_m: float, height_m: float = 0.0
    ) -> tuple[float, float, float]:
        """Scenario (x, y, height) -> geodetic (lat_deg, lon_deg, alt_m)."""
        return self.ned.ned_to_geodetic(y_m, x_m, -height_m)

    def geodetic_to_xy(
        self, lat_deg: float, lon_deg: float, alt_m: float
    ) -> tuple[float, float, float]:
        """Geodetic -> scenario (x_m, y_m, height_m)."""
        n, e, d = self.ned.geodetic_to_ned(lat_deg, lon_deg, alt_m)
        return e, n, -d

    def vehicle_frame(self, home: HomePosition) -> VehicleFrame:
        """The transform between this scenario frame and a vehicle's local NED (from its home)."""
        return VehicleFrame(self, home)

    def home_offset(self, home: HomePosition) -> tuple[float, float, float]:
        """Scenario (x_m, y_m, height_m) of the vehicle's local NED origin."""
        return self.vehicle_frame(home).origin_xyz_m
