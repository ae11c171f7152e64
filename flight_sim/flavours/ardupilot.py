"""ArduPilot Copter: plain mode numbers; GUIDED flies setpoints and DO_REPOSITION; NAV_TAKEOFF is
metres above home and only in GUIDED; the mission runs in AUTO."""

from __future__ import annotations

from typing import ClassVar

from pymavlink import mavutil

from flight_sim.flavours.base import FlavourProfile
from flight_sim.modes import Mode

M = mavutil.mavlink

# ArduPilot Copter mode numbers.
APM_AUTO = 3
APM_GUIDED = 4
APM_LOITER = 5
APM_RTL = 6
APM_LAND = 9
APM_BRAKE = 17

APM_MODES: dict[int, Mode] = {
    APM_AUTO: Mode.MISSION,
    APM_GUIDED: Mode.GUIDED,
    APM_LOITER: Mode.HOLD,
    APM_RTL: Mode.RTL,
    APM_LAND: Mode.LAND,
    APM_BRAKE: Mode.BRAKE,
}


class ArduPilotProfile(FlavourProfile):
    name = "ardupilot"
    autopilot_type = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    custom_modes: ClassVar[dict[Mode, int]] = {mode: number for number, mode in APM_MODES.items()}
    tracking_mode = Mode.GUIDED
    reposition_mode = Mode.GUIDED
    takeoff_mode = None
    after_takeoff_mode = None
    after_landing_mode = None
    int_params_bytewise = False
    supports_orbit = False
    rejects_unknown_items = False
    mission_seq0_is_home = True
    position_target_reports_yaw = False  # GCS_MAVLINK_Copter::send_position_target_local_ned
    # FENCE_ACTION: 0 report only, 1 RTL (or land), 2 land, 3 SmartRTL (flown as RTL), 4 brake
    # (flown as hold), 5 SmartRTL or land.
    fence_action_param = "FENCE_ACTION"
    fence_actions: ClassVar[dict[int, str]] = {
        0: "none",
        1: "rtl",
        2: "land",
        3: "rtl",
        4: "hold",
        5: "rtl",
    }
    default_fence_action = 1
    fence_alt_max_param = "FENCE_ALT_MAX"
    fence_alt_min_param = "FENCE_ALT_MIN"

    def takeoff_height_m(
        self, alt_param: float, home_alt_m: float, default_m: float, mode: Mode
    ) -> float | None:
        if mode is not Mode.GUIDED:
            return None
        return super().takeoff_height_m(alt_param, home_alt_m, default_m, mode)
