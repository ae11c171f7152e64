"""The flight before the instants: take-off to the working altitude, transit to the initial
positions. Both tick the fleet all along (links, modes, vehicle clock), so a long climb at real
time is not a clock stall and a vehicle that drops out of its position mode is named at once.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

from uavctl.fleet import (
    AT_GOAL_M,
    Fleet,
    FleetVehicle,
    LinkStatus,
    RunAbortedError,
    VehicleStalledError,
)
from uavctl.mavlink import AreaBox, SetpointStreamer, clamp_setpoint
from uavctl.mavlink.takeoff import TakeoffPlan, start_take_off

PHASE_TICK_S = 0.1  # wall period of the take-off / transit loops
TAKEOFF_TOLERANCE_M = 2.0
ARRIVAL_TOLERANCE_M = AT_GOAL_M  # 3-D distance counting as "at the initial position"
TRANSIT_LEAD_M = 100.0  # carrot distance during the transit: the clamp's max step there


def take_off(
    fleet: Fleet,
    streamer: SetpointStreamer,
    altitude_m: float,
    *,
    timeout_s: float,
    tick: Callable[[], float],
) -> None:
    """Each vehicle's flavour sequence (skipped when airborne), then wait, ticking, for all."""
    plans: list[tuple[FleetVehicle, TakeoffPlan]] = []
    for v in fleet.vehicles:
        home_height_m = v.frame.origin_xyz_m[2]
        plan = start_take_off(v.link, streamer, altitude_m - home_height_m, flavour=v.flavour)
        plans.append((v, plan))
        fleet.recorder.event(
            "take_off", vehicle=v.index, flavour=str(plan.flavour), launched=plan.launched
        )
    launched = [(v, p) for v, p in plans if p.launched]
    if launched:
        fleet.note(f"taking off {len(launched)} vehicle(s) to {altitude_m:.0f} m")
        _wait_take_off(fleet, streamer, launched, altitude_m, timeout_s, tick)


def _wait_take_off(
    fleet: Fleet,
    streamer: SetpointStreamer,
    plans: list[tuple[FleetVehicle, TakeoffPlan]],
    altitude_m: float,
    timeout_s: float,
    tick: Callable[[], float],
) -> None:
    fleet.clock.start_stall_timer()
    deadline = time.monotonic() + timeout_s
    waiting = dict(enumerate(plans))
    for v, _ in plans:  # for the distance in a stall report
        x, y, _z = fleet.reported_xyz(v)
        v.goal_xyz_m = (x, y, altitude_m)
    while waiting:
        tick()
        for k, (v, plan) in list(waiting.items()):
            if v.status is LinkStatus.NOT_FOLLOWING:
                raise VehicleStalledError(fleet.stall_text(v, "stopped its take-off"))
            s = v.link.state()
            if s.has_local_position and abs(s.down_m - plan.target.down_m) <= TAKEOFF_TOLERANCE_M:
                streamer.set_target(v.link, plan.target)  # hold there (ArduPilot too)
                v.goal_xyz_m = None
                del waiting[k]
        if time.monotonic() > deadline:
            parts = [
                f"{v.label} at {v.link.state().height_m:.1f} m, mode {v.mode_text()}"
                for v, _ in waiting.values()
            ]
            raise RunAbortedError(
                f"take-off to {altitude_m:.0f} m not done within {timeout_s:.0f} s "
                "(--takeoff-timeout-s): " + "; ".join(parts)
            )
        time.sleep(PHASE_TICK_S)


def transit(
    fleet: Fleet,
    goals: Sequence[tuple[float, float, float]],
    *,
    area: AreaBox,
    band_m: tuple[float, float],
    timeout_s: float,
    tick: Callable[[], float],
    on_tick: Callable[[], None],
) -> None:
    """Fly every vehicle to its goal (clamped carrot); checks modes and progress on the way."""
    fleet.note("flying to the initial positions")
    fleet.set_goals(list(goals))
    deadline = time.monotonic() + timeout_s
    while True:
        tick()
        fleet.check_transit_progress()
        arrived = True
        for v, goal in zip(fleet.vehicles, goals, strict=True):
            if v.status is LinkStatus.LOST:
                continue
            current = fleet.reported_xyz(v)
            setpoint = clamp_setpoint(
                goal, current, area=area, height_band_m=band_m, max_step_m=TRANSIT_LEAD_M
            )
            fleet.send(v, setpoint.xyz_m)
            if math.dist(goal, current) > ARRIVAL_TOLERANCE_M:
                arrived = False
        on_tick()
        if arrived:
            fleet.clear_goals()
            return
        if time.monotonic() > deadline:
            distances = [
                f"{v.label} {math.dist(g, fleet.reported_xyz(v)):.0f} m ({v.mode_text()})"
                for v, g in zip(fleet.vehicles, goals, strict=True)
            ]
            raise RunAbortedError(
                f"vehicles did not reach the initial positions within {timeout_s:.0f} s "
                "(--transit-timeout-s): distance to goal " + ", ".join(distances)
            )
        time.sleep(PHASE_TICK_S)
