"""Message builders: what the vehicle reports, encoded from its state. Pure reads of a
``MavlinkVehicle``; the stream scheduler (``flight_sim/streams.py``) decides when."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from flight_sim.autopilot import wrap_pi

if TYPE_CHECKING:
    from flight_sim.mavlink_endpoint import MavlinkVehicle

M = mavutil.mavlink

SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_PREARM_CHECK
    | M.MAV_SYS_STATUS_GEOFENCE
)
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)


def time_boot_ms(ep: MavlinkVehicle) -> int:
    return int(ep.sim_time_s * 1000.0) & 0xFFFFFFFF


def heartbeat(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    armed = ep.autopilot.armed
    base_mode = (
        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        | M.MAV_MODE_FLAG_GUIDED_ENABLED
    )
    if armed:
        base_mode |= M.MAV_MODE_FLAG_SAFETY_ARMED
    if ep.failed:
        status = M.MAV_STATE_CRITICAL
    else:
        status = M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
    return ep.mav_out.heartbeat_encode(
        M.MAV_TYPE_QUADROTOR,
        ep.profile.autopilot_type,
        base_mode,
        ep.profile.custom_mode(ep.mode),
        status,
        3,
    )


def sys_status(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    health = SENSORS if not ep.failed else 0
    if ep.fence.breached:
        health &= ~M.MAV_SYS_STATUS_GEOFENCE
    return ep.mav_out.sys_status_encode(
        SENSORS, SENSORS, health, 100, 16000, -1, 100, 0, 0, 0, 0, 0, 0
    )


def gps_raw_int(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    v = ep.vehicle
    s = v.state
    speed_cms = int(math.hypot(s.v_north_mps, s.v_east_mps) * 100)
    cog_cdeg = int(math.degrees(math.atan2(s.v_east_mps, s.v_north_mps)) * 100) % 36000
    return ep.mav_out.gps_raw_int_encode(
        int(ep.sim_time_s * 1e6),
        M.GPS_FIX_TYPE_3D_FIX,
        int(v.lat_deg * 1e7),
        int(v.lon_deg * 1e7),
        int(v.alt_m * 1000),
        80,
        120,
        speed_cms,
        cog_cdeg,
        14,
    )


def attitude(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    s = ep.vehicle.state
    return ep.mav_out.attitude_encode(
        time_boot_ms(ep),
        s.roll_rad,
        s.pitch_rad,
        wrap_pi(s.yaw_rad),
        s.roll_rate_rps,
        s.pitch_rate_rps,
        s.yaw_rate_rps,
    )


def global_position_int(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    v = ep.vehicle
    s = v.state
    heading_cdeg = int(math.degrees(s.yaw_rad) * 100) % 36000
    return ep.mav_out.global_position_int_encode(
        time_boot_ms(ep),
        int(v.lat_deg * 1e7),
        int(v.lon_deg * 1e7),
        int(v.alt_m * 1000),
        int(-s.down_m * 1000),
        int(s.v_north_mps * 100),
        int(s.v_east_mps * 100),
        int(s.v_down_mps * 100),
        heading_cdeg,
    )


def local_position_ned(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    s = ep.vehicle.state
    return ep.mav_out.local_position_ned_encode(
        time_boot_ms(ep),
        s.north_m,
        s.east_m,
        s.down_m,
        s.v_north_mps,
        s.v_east_mps,
        s.v_down_mps,
    )


# POSITION_TARGET_LOCAL_NED type_mask bits: accelerations are never set here (nor accepted).
_ACC_IGNORE = (
    M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)


def position_target_local_ned(ep: MavlinkVehicle) -> mavlink2.MAVLink_message | None:
    """The target the autopilot follows, local NED (home origin, as LOCAL_POSITION_NED); None
    while it follows no external setpoint (the stream then stays silent)."""
    target = ep.setpoints.followed()
    if target is None:
        return None
    mask = _ACC_IGNORE
    n, e, d = target.north_m, target.east_m, target.down_m
    if n is None or e is None:
        mask |= M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    if d is None:
        mask |= M.POSITION_TARGET_TYPEMASK_Z_IGNORE
    yaw, yaw_rate = target.yaw_rad, target.yaw_rate_rps
    if yaw is None or not ep.profile.position_target_reports_yaw:
        mask |= M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    if yaw_rate is None or not ep.profile.position_target_reports_yaw:
        mask |= M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    return ep.mav_out.position_target_local_ned_encode(
        time_boot_ms(ep),
        M.MAV_FRAME_LOCAL_NED,
        mask,
        0.0 if n is None else n,
        0.0 if e is None else e,
        0.0 if d is None else d,
        target.v_north_mps,
        target.v_east_mps,
        target.v_down_mps,
        0.0,
        0.0,
        0.0,
        0.0 if yaw is None else yaw,
        0.0 if yaw_rate is None else yaw_rate,
    )


def extended_sys_state(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    return ep.mav_out.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, ep.landed_state)


def home_position(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    home = ep.vehicle.home
    return ep.mav_out.home_position_encode(
        int(home.lat_deg * 1e7),
        int(home.lon_deg * 1e7),
        int(home.alt_m * 1000),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        int(ep.sim_time_s * 1e6),
    )


def system_time(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    return ep.mav_out.system_time_encode(int(time.time() * 1e6), time_boot_ms(ep))


def autopilot_version(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    return ep.mav_out.autopilot_version_encode(
        CAPABILITIES,
        0x01000000,
        0,
        0,
        0,
        b"\0" * 8,
        b"\0" * 8,
        b"\0" * 8,
        0,
        0,
        ep.system_id,
        [0] * 18,
    )


def mission_current(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    return ep.missions.mission_current()


# A builder returns None when there is nothing to report now (the message is then not sent).
BUILDERS: dict[int, Callable[[MavlinkVehicle], mavlink2.MAVLink_message | None]] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
}
