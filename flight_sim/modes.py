"""Flight modes: the logical modes flight_sim flies. How each autopilot flavour numbers them in
HEARTBEAT.custom_mode lives in that flavour's profile (``flight_sim/flavours/``)."""

from __future__ import annotations

import enum


class Mode(enum.Enum):
    """What the vehicle does; each flavour reports it with its own custom_mode."""

    HOLD = "hold"  # PX4 AUTO.LOITER ("Hold"), ArduPilot LOITER
    POSCTL = "posctl"  # PX4 POSCTL: flown as hold (no sticks here)
    BRAKE = "brake"  # ArduPilot BRAKE: flown as hold
    TAKEOFF = "takeoff"  # PX4 AUTO.TAKEOFF
    OFFBOARD = "offboard"  # PX4 OFFBOARD
    GUIDED = "guided"  # ArduPilot GUIDED
    MISSION = "mission"  # PX4 AUTO.MISSION, ArduPilot AUTO: fly the uploaded mission
    ORBIT = "orbit"  # PX4 orbit (MAV_CMD_DO_ORBIT)
    LAND = "land"
    RTL = "rtl"


HOLD_LIKE = frozenset({Mode.HOLD, Mode.POSCTL, Mode.BRAKE})
TRACKING = frozenset({Mode.OFFBOARD, Mode.GUIDED})
