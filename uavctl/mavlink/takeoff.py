"""Take-off sequences (the flavour profile's `takeoff`), for one vehicle or a whole fleet at once.

- PX4 (PRESTREAM_THEN_POSITION_MODE): stream setpoints at the current position (PX4 refuses
  OFFBOARD unless setpoints already arrive at > 2 Hz), arm, switch to OFFBOARD, then raise the
  setpoint to the take-off altitude.
- ArduPilot Copter (POSITION_MODE_THEN_NAV_TAKEOFF): GUIDED, arm, MAV_CMD_NAV_TAKEOFF to the
  altitude, wait to reach it, then stream a position target at that altitude.

A vehicle that is already armed and airborne is not re-armed or re-launched; it is only put in
the position-following mode with a target at the take-off altitude above where it is.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavctl.mavlink.commands import (
    FlightMode,
    arm,
    in_mode,
    set_mode,
    takeoff,
    vehicle_flavour,
)
from uavctl.mavlink.connection import VehicleLink
from uavctl.mavlink.profiles import TakeoffSequence, profile_for
from uavctl.mavlink.streamer import PositionTarget, SetpointStreamer
from uavctl.mavlink.telemetry import Flavour, VehicleState

AIRBORNE_MIN_HEIGHT_M = 1.0  # without EXTENDED_SYS_STATE, higher than this above origin = flying
DEFAULT_TAKEOFF_TIMEOUT_S = 60.0
DEFAULT_ALTITUDE_TOLERANCE_M = 1.0
POSITION_WAIT_S = 5.0  # for the first LOCAL_POSITION_NED


def is_airborne(state: VehicleState) -> bool:
    """In the air: EXTENDED_SYS_STATE's landed state when known, else height above origin."""
    if state.landed_state in (
        mavlink2.MAV_LANDED_STATE_IN_AIR,
        mavlink2.MAV_LANDED_STATE_TAKEOFF,
        mavlink2.MAV_LANDED_STATE_LANDING,
    ):
        return True
    if state.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND:
        return False
    return state.has_local_position and state.height_m > AIRBORNE_MIN_HEIGHT_M


@dataclass(frozen=True)
class TakeoffPlan:
    link: VehicleLink
    flavour: Flavour
    target: PositionTarget  # where the vehicle holds once up
    launched: bool  # False: it was already airborne and armed


def start_take_off(
    link: VehicleLink,
    streamer: SetpointStreamer,
    altitude_m: float,
    *,
    flavour: Flavour | None = None,
    prestream_timeout_s: float = 5.0,
) -> TakeoffPlan:
    """Run the flavour's sequence up to the climb; returns without waiting for the altitude.

    `altitude_m` is the height above the vehicle's local origin (its home).
    """
    flavour = vehicle_flavour(link, flavour)
    state = link.wait_for(lambda s: s.has_local_position, POSITION_WAIT_S, "LOCAL_POSITION_NED")
    up = PositionTarget(state.north_m, state.east_m, -altitude_m)
    airborne = state.armed and is_airborne(state)
    profile = profile_for(flavour)
    if profile.takeoff is TakeoffSequence.PRESTREAM_THEN_POSITION_MODE:
        count = profile.prestream_setpoints
        if not airborne:
            streamer.set_target(link, PositionTarget(state.north_m, state.east_m, state.down_m))
            link_wait_setpoints(streamer, link, count, prestream_timeout_s)
            arm(link)
        else:
            streamer.set_target(link, up)
            link_wait_setpoints(streamer, link, count, prestream_timeout_s)
        if not in_mode(link, FlightMode.POSITION, flavour):
            set_mode(link, FlightMode.POSITION, flavour=flavour)
        streamer.set_target(link, up)
    else:
        if not in_mode(link, FlightMode.POSITION, flavour):
            set_mode(link, FlightMode.POSITION, flavour=flavour)
        if airborne:
            streamer.set_target(link, up)
        else:
            # ArduPilot ignores position targets while landed; NAV_TAKEOFF does the climb and
            # the target is streamed only once the altitude is reached (wait_take_off).
            streamer.clear(link)
            arm(link)
            takeoff(link, altitude_m)
    return TakeoffPlan(link, flavour, up, launched=not airborne)


def link_wait_setpoints(
    streamer: SetpointStreamer, link: VehicleLink, count: int, timeout_s: float
) -> None:
    """Wait until the streamer has sent `count` setpoints to `link` (bounded)."""
    deadline = time.monotonic() + timeout_s
    while streamer.sent_count(link) < count:
        if time.monotonic() > deadline:
            raise TimeoutError(
                f"vehicle {link.name}: only {streamer.sent_count(link)} of {count} setpoints "
                f"streamed within {timeout_s:.1f} s"
            )
        time.sleep(0.01)


def wait_take_off(
    plans: Sequence[TakeoffPlan],
    streamer: SetpointStreamer,
    *,
    timeout_s: float = DEFAULT_TAKEOFF_TIMEOUT_S,
    tolerance_m: float = DEFAULT_ALTITUDE_TOLERANCE_M,
) -> None:
    """Wait (one shared deadline) until every vehicle is within `tolerance_m` of its altitude;
    then make sure each one streams its hold target."""
    deadline = time.monotonic() + timeout_s
    for plan in plans:
        target_down_m = plan.target.down_m
        plan.link.wait_for(
            lambda s, d=target_down_m: s.has_local_position and abs(s.down_m - d) <= tolerance_m,
            max(0.0, deadline - time.monotonic()),
            f"take-off to {-target_down_m:.1f} m (±{tolerance_m} m)",
        )
        streamer.set_target(plan.link, plan.target)


def take_off(
    links: Sequence[VehicleLink],
    streamer: SetpointStreamer,
    altitude_m: float,
    *,
    flavour: Flavour | None = None,
    timeout_s: float = DEFAULT_TAKEOFF_TIMEOUT_S,
    tolerance_m: float = DEFAULT_ALTITUDE_TOLERANCE_M,
) -> list[TakeoffPlan]:
    """Take every vehicle off to `altitude_m` (started one after another, climbing together)."""
    plans = [start_take_off(link, streamer, altitude_m, flavour=flavour) for link in links]
    wait_take_off(plans, streamer, timeout_s=timeout_s, tolerance_m=tolerance_m)
    return plans
