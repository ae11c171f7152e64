"""flight_sim flies its lean copy of the F450 (no sensor systems, no disengaged SCAS or mixer,
flight_sim/aircraft/F450_lean/) for speed; it must fly exactly as JSBSim's stock F450: the same
states to the last bit, tick by tick, through take-off, a hop with yaw, hover in turbulence and
a landing to disarm. Real JSBSim, both models side by side."""

from __future__ import annotations

import pytest

from flight_sim import properties as props
from flight_sim.autopilot import Autopilot, Phase, Target
from flight_sim.vehicle import (
    CONTROL_DT_S,
    MODEL_NAME,
    STOCK_MODEL_NAME,
    Geodetic,
    Vehicle,
    Wind,
)

HOME = Geodetic(47.397742, 8.545594, 488.0)
WIND = Wind(north_mps=2.0, east_mps=-1.0, turbulence_severity=3, turbulence_wind_at_20ft_mps=4.0)
# Read beside the vehicle state: rotor speeds and the ESC commands (the lean FCS's output).
EXTRA_PROPERTIES = [f"propulsion/engine[{k}]/propeller-rpm" for k in range(4)] + [
    f"fcs/throttle-pos-norm[{k}]" for k in range(4)
]


def _snapshot(vehicle: Vehicle) -> tuple[float, ...]:
    s = vehicle.state
    return (
        vehicle.lat_deg,
        vehicle.lon_deg,
        vehicle.alt_m,
        vehicle.height_agl_m,
        s.north_m,
        s.east_m,
        s.down_m,
        s.v_north_mps,
        s.v_east_mps,
        s.v_down_mps,
        s.roll_rad,
        s.pitch_rad,
        s.yaw_rad,
        s.roll_rate_rps,
        s.pitch_rate_rps,
        s.yaw_rate_rps,
        float(s.on_ground),
        *(vehicle.fdm[name] for name in EXTRA_PROPERTIES),
        vehicle.fdm[props.SIM_TIME_SEC],
    )


def _fly(model: str, airborne_alt_m: float | None) -> tuple[list[tuple[float, ...]], list[Phase]]:
    """A whole flight of ``model``: every tick's snapshot and autopilot phase."""
    vehicle = Vehicle(HOME, airborne_alt_m=airborne_alt_m, wind=WIND, seed=7, model=model)
    autopilot = Autopilot()
    snapshots: list[tuple[float, ...]] = []
    phases: list[Phase] = []

    def run(seconds: float) -> None:
        for _ in range(round(seconds / CONTROL_DT_S)):
            vehicle.set_motors(autopilot.update(CONTROL_DT_S, vehicle.state))
            vehicle.step()
            snapshots.append(_snapshot(vehicle))
            phases.append(autopilot.phase)

    run(0.2)
    if airborne_alt_m is None:
        assert autopilot.arm()
        assert autopilot.takeoff(6.0)
    else:
        autopilot.start_airborne()
    run(6.0)
    autopilot.track(Target(north_m=12.0, east_m=-6.0, down_m=-8.0, yaw_rad=1.0))
    run(8.0)
    assert autopilot.land()
    run(14.0)
    return snapshots, phases


@pytest.mark.parametrize("airborne_alt_m", [None, 20.0], ids=["from-ground", "airborne"])
def test_lean_model_flies_bit_for_bit_as_the_stock_f450(airborne_alt_m: float | None) -> None:
    lean, lean_phases = _fly(MODEL_NAME, airborne_alt_m)
    stock, stock_phases = _fly(STOCK_MODEL_NAME, airborne_alt_m)
    assert len(lean) == len(stock)
    for tick, (a, b) in enumerate(zip(lean, stock, strict=True)):
        assert a == b, f"tick {tick}: lean and stock F450 states differ"
    assert lean_phases == stock_phases
    # The flight went through what it is meant to cover (else the comparison proves little).
    assert Phase.TRACK in stock_phases
    assert stock_phases[-1] is Phase.DISARMED
    peak_m = max(-snap[6] for snap in stock)
    assert peak_m > 5.0
    # Differential thrust happened (the path the stock SCAS/mixer would touch).
    assert max(abs(snap[14]) for snap in stock) > 0.05
