"""JSBSim flight tests: the real F450 model flown by the autopilot, stepped in sim time."""

from __future__ import annotations

import math

import pytest

from flight_sim.autopilot import Autopilot, Phase, Target
from flight_sim.vehicle import CONTROL_DT_S, Geodetic, Vehicle, VehicleFaultError, Wind

HOME = Geodetic(47.397742, 8.545594, 488.0)


def run(vehicle: Vehicle, autopilot: Autopilot, seconds: float) -> None:
    for _ in range(round(seconds / CONTROL_DT_S)):
        vehicle.set_motors(autopilot.update(CONTROL_DT_S, vehicle.state))
        vehicle.step()


def run_until(vehicle: Vehicle, autopilot: Autopilot, done, max_seconds: float) -> float:
    """Step until ``done()``; returns the sim seconds it took (fails past ``max_seconds``)."""
    for i in range(round(max_seconds / CONTROL_DT_S)):
        vehicle.set_motors(autopilot.update(CONTROL_DT_S, vehicle.state))
        vehicle.step()
        if done():
            return (i + 1) * CONTROL_DT_S
    pytest.fail(f"condition not reached within {max_seconds} sim seconds")


def test_rests_on_the_ground_without_chatter() -> None:
    vehicle = Vehicle(HOME)
    autopilot = Autopilot()
    run(vehicle, autopilot, 2.0)
    s = vehicle.state
    assert s.on_ground
    assert abs(s.down_m) < 0.01
    assert abs(s.v_down_mps) < 0.01


def test_takeoff_hop_hold_land_disarm() -> None:
    vehicle = Vehicle(HOME)
    autopilot = Autopilot()
    run(vehicle, autopilot, 0.2)
    assert autopilot.arm()
    assert autopilot.takeoff(20.0)
    run_until(vehicle, autopilot, lambda: autopilot.phase is Phase.TRACK, 30.0)
    assert abs(vehicle.state.down_m + 20.0) < 0.6

    autopilot.track(Target(north_m=50.0, east_m=30.0, down_m=-20.0, yaw_rad=0.0))

    def near() -> bool:
        s = vehicle.state
        return math.dist((s.north_m, s.east_m, s.down_m), (50.0, 30.0, -20.0)) < 0.5

    settle_s = run_until(vehicle, autopilot, near, 20.0)
    assert settle_s < 15.0
    # Hold within 0.5 m for 10 s.
    worst_m = 0.0
    for _ in range(round(10.0 / CONTROL_DT_S)):
        vehicle.set_motors(autopilot.update(CONTROL_DT_S, vehicle.state))
        s = vehicle.step()
        worst_m = max(worst_m, math.dist((s.north_m, s.east_m, s.down_m), (50.0, 30.0, -20.0)))
    assert worst_m < 0.5

    assert autopilot.land()
    run_until(vehicle, autopilot, lambda: autopilot.phase is Phase.DISARMED, 40.0)
    s = vehicle.state
    assert s.on_ground
    assert math.hypot(s.north_m - 50.0, s.east_m - 30.0) < 0.5
    # The local frame is about home: the geodetic position agrees with it.
    lat_deg, lon_deg, _ = vehicle.frame.geodetic_from_ned(s.north_m, s.east_m, s.down_m)
    assert abs(lat_deg - vehicle.lat_deg) < 1e-7
    assert abs(lon_deg - vehicle.lon_deg) < 1e-7


def test_airborne_start_holds_altitude() -> None:
    vehicle = Vehicle(HOME, airborne_alt_m=100.0)
    autopilot = Autopilot()
    autopilot.update(CONTROL_DT_S, vehicle.state)
    autopilot.start_airborne()
    run(vehicle, autopilot, 5.0)
    s = vehicle.state
    assert not s.on_ground
    assert abs(s.down_m + 100.0) < 0.5
    assert math.hypot(s.north_m, s.east_m) < 0.5


def test_wind_is_rejected_by_the_integrators() -> None:
    vehicle = Vehicle(HOME, airborne_alt_m=30.0, wind=Wind(north_mps=5.0, east_mps=-3.0))
    autopilot = Autopilot()
    autopilot.update(CONTROL_DT_S, vehicle.state)
    autopilot.start_airborne()
    run(vehicle, autopilot, 20.0)
    s = vehicle.state
    assert math.dist((s.north_m, s.east_m, s.down_m), (0.0, 0.0, -30.0)) < 0.5


def test_turbulence_differs_per_seed() -> None:
    def drift(seed: int) -> tuple[float, float]:
        wind = Wind(turbulence_severity=4, turbulence_wind_at_20ft_mps=8.0)
        vehicle = Vehicle(HOME, airborne_alt_m=30.0, wind=wind, seed=seed)
        autopilot = Autopilot()
        autopilot.update(CONTROL_DT_S, vehicle.state)
        autopilot.start_airborne()
        run(vehicle, autopilot, 3.0)
        return vehicle.state.north_m, vehicle.state.east_m

    assert drift(1) != drift(2)
    assert drift(3) == drift(3)


def test_nan_state_is_detected() -> None:
    vehicle = Vehicle(HOME)
    vehicle.set_motors((math.nan,) * 4)
    with pytest.raises(VehicleFaultError):
        for _ in range(50):
            vehicle.step()
