"""Frames: WGS-84 round trips, known values, and the scenario <-> vehicle NED mapping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavctl.mavlink.frames import (
    WGS84_A_M,
    WGS84_B_M,
    WGS84_E2,
    HomePosition,
    LocalNedFrame,
    ScenarioFrame,
    ecef_to_geodetic,
    geodetic_to_ecef,
)

ORIGIN = (47.397742, 8.545594, 488.0)
SPHERE_RADIUS_M = 6371000.0


def test_ecef_known_values() -> None:
    np.testing.assert_allclose(geodetic_to_ecef(0.0, 0.0, 0.0), [WGS84_A_M, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(geodetic_to_ecef(90.0, 0.0, 0.0), [0.0, 0.0, WGS84_B_M], atol=1e-6)
    np.testing.assert_allclose(
        geodetic_to_ecef(0.0, 90.0, 100.0), [0.0, WGS84_A_M + 100.0, 0.0], atol=1e-6
    )


@pytest.mark.parametrize(
    "lat, lon, alt",
    [(47.4, 8.5, 488.0), (-33.9, 151.2, 0.0), (89.9999, -170.0, 5000.0), (0.0, 180.0, -50.0)],
)
def test_geodetic_ecef_round_trip(lat: float, lon: float, alt: float) -> None:
    lat2, lon2, alt2 = ecef_to_geodetic(geodetic_to_ecef(lat, lon, alt))
    assert lat2 == pytest.approx(lat, abs=1e-10)
    assert math.remainder(lon2 - lon, 360.0) == pytest.approx(0.0, abs=1e-10)
    assert alt2 == pytest.approx(alt, abs=1e-6)


def test_ned_round_trip() -> None:
    frame = LocalNedFrame(*ORIGIN)
    for ned in [(300.0, 300.0, -50.0), (-1200.0, 40.0, 3.0), (0.0, 0.0, 0.0)]:
        lat, lon, alt = frame.ned_to_geodetic(*ned)
        assert frame.geodetic_to_ned(lat, lon, alt) == pytest.approx(ned, abs=1e-6)


def test_300_m_offsets_match_radii_of_curvature_not_a_sphere() -> None:
    lat0, lon0, alt0 = ORIGIN
    phi = math.radians(lat0)
    w = math.sqrt(1.0 - WGS84_E2 * math.sin(phi) ** 2)
    meridian_radius_m = WGS84_A_M * (1.0 - WGS84_E2) / w**3
    prime_radius_m = WGS84_A_M / w
    frame = LocalNedFrame(*ORIGIN)
    # arcs at the point's own height: radius of curvature + altitude
    dlat_deg = math.degrees(300.0 / (meridian_radius_m + alt0))
    dlon_deg = math.degrees(300.0 / ((prime_radius_m + alt0) * math.cos(phi)))
    n, e, d = frame.geodetic_to_ned(lat0 + dlat_deg, lon0, alt0)
    assert n == pytest.approx(300.0, abs=5e-3)
    assert e == pytest.approx(0.0, abs=1e-6)
    assert d == pytest.approx(300.0**2 / (2 * meridian_radius_m), abs=1e-3)  # curvature drop
    n, e, d = frame.geodetic_to_ned(lat0, lon0 + dlon_deg, alt0)
    assert e == pytest.approx(300.0, abs=5e-3)
    # the flat-sphere approximation would be this far off: tens of cm, so the test has teeth
    sphere_east_m = math.radians(dlon_deg) * SPHERE_RADIUS_M * math.cos(phi)
    assert abs(sphere_east_m - 300.0) > 0.1


def test_scenario_axes_x_east_y_north_height_up() -> None:
    scenario = ScenarioFrame(*ORIGIN)
    lat, lon, alt = scenario.xy_to_geodetic(0.0, 100.0, 0.0)
    assert lat > ORIGIN[0] and lon == pytest.approx(ORIGIN[1], abs=1e-9)
    lat, lon, alt = scenario.xy_to_geodetic(100.0, 0.0, 20.0)
    assert lon > ORIGIN[1] and alt == pytest.approx(ORIGIN[2] + 20.0, abs=1e-3)
    assert scenario.geodetic_to_xy(*scenario.xy_to_geodetic(123.0, -45.0, 30.0)) == pytest.approx(
        (123.0, -45.0, 30.0), abs=1e-6
    )


def test_vehicle_frame_round_trip_and_home_offset() -> None:
    scenario = ScenarioFrame(*ORIGIN)
    home_geo = scenario.xy_to_geodetic(250.0, 400.0, 2.0)
    vehicle = scenario.vehicle_frame(HomePosition(*home_geo))
    assert vehicle.origin_xyz_m == pytest.approx((250.0, 400.0, 2.0), abs=1e-6)
    assert scenario.home_offset(HomePosition(*home_geo)) == pytest.approx((250.0, 400.0, 2.0))
    # a point 30 m N, 50 m E and 40 m up of home is at x+50, y+30 (to curvature, mm here)
    x, y, h = vehicle.ned_to_xyz(30.0, 50.0, -40.0)
    assert (x, y, h) == pytest.approx((300.0, 430.0, 42.0), abs=0.05)
    assert vehicle.xyz_to_ned(x, y, h) == pytest.approx((30.0, 50.0, -40.0), abs=1e-6)
    # the same geodetic point through both paths agrees exactly
    geo = LocalNedFrame(*home_geo).ned_to_geodetic(30.0, 50.0, -40.0)
    assert scenario.geodetic_to_xy(*geo) == pytest.approx((x, y, h), abs=1e-6)


def test_home_with_local_offset() -> None:
    scenario = ScenarioFrame(*ORIGIN)
    origin_geo = scenario.xy_to_geodetic(100.0, 100.0, 0.0)
    # home sits 20 m N / 10 m E / 1 m up of the local origin (EKF origin != home)
    home_geo = LocalNedFrame(*origin_geo).ned_to_geodetic(20.0, 10.0, -1.0)
    home = HomePosition(*home_geo, x_m=20.0, y_m=10.0, z_m=-1.0)
    vehicle = scenario.vehicle_frame(home)
    assert vehicle.origin_xyz_m == pytest.approx((100.0, 100.0, 0.0), abs=1e-4)
