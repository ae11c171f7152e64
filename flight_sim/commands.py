"""Commands: COMMAND_LONG / COMMAND_INT -> what the vehicle does, always answered with
COMMAND_ACK (UNSUPPORTED for anything not listed in ``CommandHandler.handlers``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from flight_sim.autopilot import Target
from flight_sim.modes import Mode
from flight_sim.setpoints import GLOBAL_AMSL_FRAMES, GLOBAL_RELATIVE_FRAMES

if TYPE_CHECKING:
    from flight_sim.mavlink_endpoint import MavlinkVehicle

M = mavutil.mavlink
FORCE_DISARM_MAGIC = 21196
MAX_SPEED_MPS = 20.0

Params7 = tuple[float, float, float, float, float, float, float]
Handler = Callable[[Params7, "int | None"], int]


class CommandHandler:
    """Commands of one vehicle; ``frame`` is COMMAND_INT's frame, None for COMMAND_LONG."""

    def __init__(self, ep: MavlinkVehicle) -> None:
        self._ep = ep
        self.handlers: dict[int, Handler] = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            M.MAV_CMD_DO_SET_MODE: self._do_set_mode,
            M.MAV_CMD_NAV_TAKEOFF: lambda p, f: self.takeoff(p[6]),
            M.MAV_CMD_NAV_LAND: lambda p, f: self._mode_result(Mode.LAND),
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda p, f: self._mode_result(Mode.RTL),
            M.MAV_CMD_DO_REPOSITION: self._reposition,
            M.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: lambda p, f: ep.streams.set_interval(int(p[0]), p[1]),
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._capabilities,
            M.MAV_CMD_MISSION_START: self._mission_start,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_mission_current,
        }
        if ep.profile.supports_orbit:
            self.handlers[M.MAV_CMD_DO_ORBIT] = self._orbit

    def handle_long(self, msg: mavlink2.MAVLink_message) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._handle(msg, msg.command, p, None)

    def handle_int(self, msg: mavlink2.MAVLink_message) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
        self._handle(msg, msg.command, p, msg.frame)

    def ack(self, msg: mavlink2.MAVLink_message, command: int, result: int) -> None:
        ep = self._ep
        ep.send(
            ep.mav_out.command_ack_encode(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _handle(
        self, msg: mavlink2.MAVLink_message, command: int, p: Params7, frame: int | None
    ) -> None:
        counters = self._ep.counters
        counters.commands += 1
        handler = self.handlers.get(command)
        if handler is None:
            counters.unsupported_commands += 1
            result = M.MAV_RESULT_UNSUPPORTED
        else:
            try:
                result = handler(p, frame)
            except (ValueError, OverflowError):  # NaN / inf where an integer is meant
                result = M.MAV_RESULT_DENIED
        self.ack(msg, command, result)

    def _mode_result(self, mode: Mode) -> int:
        return M.MAV_RESULT_ACCEPTED if self._ep.set_mode(mode) else M.MAV_RESULT_DENIED

    # --- arming, modes, take-off -------------------------------------------------------------
    def _arm_disarm(self, p: Params7, frame: int | None) -> int:
        ep = self._ep
        ap = ep.autopilot
        if p[0] == 1.0:
            if ap.armed:
                return M.MAV_RESULT_ACCEPTED
            if ep.failed or ep.mode in (Mode.LAND, Mode.RTL) or not ap.arm():
                return M.MAV_RESULT_DENIED
            ep.on_armed()
            return M.MAV_RESULT_ACCEPTED
        if p[0] == 0.0:
            ok = ap.disarm(force=p[1] == FORCE_DISARM_MAGIC)
            return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED
        return M.MAV_RESULT_DENIED

    def _do_set_mode(self, p: Params7, frame: int | None) -> int:
        if not (int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return M.MAV_RESULT_DENIED
        mode = self._ep.profile.mode_from_do_set_mode(p[1], p[2])
        return M.MAV_RESULT_DENIED if mode is None else self._mode_result(mode)

    def takeoff(self, alt_param: float) -> int:
        ep = self._ep
        ap = ep.autopilot
        if not ap.armed or ep.failed:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if not ep.vehicle.state.on_ground:
            return M.MAV_RESULT_DENIED
        height_m = ep.profile.takeoff_height_m(
            alt_param, ep.vehicle.home.alt_m, ep.params.takeoff_alt_m, ep.mode
        )
        if height_m is None or not 0.5 <= height_m <= 5000.0:
            return M.MAV_RESULT_DENIED
        ap.takeoff(ep.fence.takeoff_height_m(height_m))
        if ep.profile.takeoff_mode is not None:
            ep.mode = ep.profile.takeoff_mode
        return M.MAV_RESULT_ACCEPTED

    # --- navigation -------------------------------------------------------------------------
    def _position_from(self, p: Params7, frame: int | None) -> tuple[float, float, float] | None:
        """NED of params 5-7 (lat, lon, alt; NaN or 0/0 keeps the current); None if invalid."""
        ep = self._ep
        state = ep.vehicle.state
        lat_deg, lon_deg, alt = p[4], p[5], p[6]
        north_m, east_m, down_m = state.north_m, state.east_m, state.down_m
        amsl = frame is None or frame in GLOBAL_AMSL_FRAMES
        if frame is not None and not amsl and frame not in GLOBAL_RELATIVE_FRAMES:
            return None
        if (
            math.isfinite(lat_deg)
            and math.isfinite(lon_deg)
            and not (lat_deg == 0 and lon_deg == 0)
        ):
            if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
                return None
            alt_amsl_m = (
                (alt if amsl else alt + ep.vehicle.home.alt_m)
                if math.isfinite(alt)
                else ep.vehicle.alt_m
            )
            north_m, east_m, down_m = ep.vehicle.frame.ned_from_geodetic(
                lat_deg, lon_deg, alt_amsl_m
            )
        elif math.isfinite(alt):
            down_m = -(alt - ep.vehicle.home.alt_m) if amsl else -alt
        return north_m, east_m, down_m

    def _reposition(self, p: Params7, frame: int | None) -> int:
        ep = self._ep
        ap = ep.autopilot
        state = ep.vehicle.state
        if not ap.armed or state.on_ground or ep.failed:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        position = self._position_from(p, frame)
        if position is None:
            return M.MAV_RESULT_DENIED
        north_m, east_m, down_m = position
        if not ep.fence.allows(north_m, east_m):
            ep.statustext(M.MAV_SEVERITY_WARNING, "reposition refused: outside geofence")
            return M.MAV_RESULT_DENIED
        yaw_rad = math.radians(p[3]) if math.isfinite(p[3]) else state.yaw_rad
        target = ep.fence.clamp_target(
            Target(north_m=north_m, east_m=east_m, down_m=down_m, yaw_rad=yaw_rad)
        )
        ep.navigator.stop()
        ep.mode = ep.profile.reposition_mode
        ap.track(target)
        return M.MAV_RESULT_ACCEPTED

    def _change_speed(self, p: Params7, frame: int | None) -> int:
        if math.isfinite(p[1]) and p[1] > 0.0:
            self._ep.autopilot.gains.max_speed_h_mps = min(p[1], MAX_SPEED_MPS)
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_ACCEPTED if p[1] == -1.0 else M.MAV_RESULT_DENIED

    def _orbit(self, p: Params7, frame: int | None) -> int:
        ep = self._ep
        if not ep.autopilot.armed or ep.vehicle.state.on_ground or ep.failed:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        position = self._position_from(p, frame)
        if position is None:
            return M.MAV_RESULT_DENIED
        if not ep.fence.allows(position[0], position[1]):
            return M.MAV_RESULT_DENIED
        yaw_behaviour = int(p[2]) if math.isfinite(p[2]) else 0
        ok = ep.navigator.start_orbit(position, p[0], p[1], yaw_behaviour)
        return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED

    def _mission_start(self, p: Params7, frame: int | None) -> int:
        ep = self._ep
        if not ep.missions.mission:
            return M.MAV_RESULT_DENIED
        first = int(p[0]) if math.isfinite(p[0]) and p[0] > 0 else None
        if first is not None and not ep.navigator.set_current(first):
            return M.MAV_RESULT_DENIED
        return self._mode_result(ep.profile.mission_mode)

    def _set_mission_current(self, p: Params7, frame: int | None) -> int:
        if not math.isfinite(p[0]):
            return M.MAV_RESULT_DENIED
        ok = self._ep.navigator.set_current(int(p[0]))
        return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED

    # --- streams ----------------------------------------------------------------------------
    def _get_interval(self, p: Params7, frame: int | None) -> int:
        ep = self._ep
        msg_id = int(p[0])
        if not 0 <= msg_id <= 0xFFFF:
            return M.MAV_RESULT_DENIED
        ep.send(ep.mav_out.message_interval_encode(msg_id, ep.streams.get_interval_us(msg_id)))
        return M.MAV_RESULT_ACCEPTED

    def _request_message(self, p: Params7, frame: int | None) -> int:
        ok = self._ep.streams.send_message(int(p[0]))
        return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED

    def _capabilities(self, p: Params7, frame: int | None) -> int:
        self._ep.streams.send_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        return M.MAV_RESULT_ACCEPTED
