"""PX4: custom_mode packs ``main << 16 | sub << 24`` (px4_custom_mode.h); OFFBOARD flies
setpoints; NAV_TAKEOFF's altitude is AMSL; integer parameters travel bytewise."""

from __future__ import annotations

import math
from typing import ClassVar

from pymavlink import mavutil

from flight_sim.flavours.base import FlavourProfile
from flight_sim.modes import Mode

M = mavutil.mavlink

# PX4 main modes and AUTO sub modes (px4_custom_mode.h).
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_SUB_AUTO_TAKEOFF = 2
PX4_SUB_AUTO_LOITER = 3
PX4_SUB_AUTO_MISSION = 4
PX4_SUB_AUTO_RTL = 5
PX4_SUB_AUTO_LAND = 6
# PX4 reports its Orbit navigation state as POSCTL / sub mode ORBIT (entered by DO_ORBIT only).
PX4_SUB_POSCTL_ORBIT = 1


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT.custom_mode for a main/sub mode pair."""
    return (main << 16) | (sub << 24)


PX4_MODES: dict[tuple[int, int], Mode] = {
    (PX4_MAIN_POSCTL, 0): Mode.POSCTL,
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER): Mode.HOLD,
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_TAKEOFF): Mode.TAKEOFF,
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION): Mode.MISSION,
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND): Mode.LAND,
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_RTL): Mode.RTL,
    (PX4_MAIN_OFFBOARD, 0): Mode.OFFBOARD,
}


class Px4Profile(FlavourProfile):
    name = "px4"
    autopilot_type = M.MAV_AUTOPILOT_PX4
    custom_modes: ClassVar[dict[Mode, int]] = {
        mode: px4_custom_mode(*key) for key, mode in PX4_MODES.items()
    } | {Mode.ORBIT: px4_custom_mode(PX4_MAIN_POSCTL, PX4_SUB_POSCTL_ORBIT)}
    tracking_mode = Mode.OFFBOARD
    reposition_mode = Mode.HOLD
    takeoff_mode = Mode.TAKEOFF
    after_takeoff_mode = Mode.HOLD
    after_landing_mode = Mode.HOLD
    int_params_bytewise = True
    supports_orbit = True
    # PX4's MavlinkReceiver::set_message_interval() errors on HEARTBEAT -> FAILED.
    essential_interval_result = M.MAV_RESULT_FAILED
    # GF_ACTION: 0 none, 1 warning, 2 hold, 3 return, 4 terminate (flown as land), 5 land.
    fence_action_param = "GF_ACTION"
    fence_actions: ClassVar[dict[int, str]] = {
        0: "none",
        1: "none",
        2: "hold",
        3: "rtl",
        4: "land",
        5: "land",
    }
    default_fence_action = 2

    def mode_from_custom(self, custom: int) -> Mode | None:
        main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
        return self._main_sub(main, sub)

    def mode_from_do_set_mode(self, param2: float, param3: float) -> Mode | None:
        return self._main_sub(int(param2), int(param3))

    @staticmethod
    def _main_sub(main: int, sub: int) -> Mode | None:
        if main != PX4_MAIN_AUTO:
            sub = 0
        return PX4_MODES.get((main, sub))

    def takeoff_height_m(
        self, alt_param: float, home_alt_m: float, default_m: float, mode: Mode
    ) -> float | None:
        # PX4: param 7 is AMSL; NaN means the MIS_TAKEOFF_ALT parameter.
        return alt_param - home_alt_m if math.isfinite(alt_param) else default_m
