"""Message builders: what the vehicle reports, encoded from its state. Pure reads of a
``MavlinkVehicle``; the stream scheduler (``flight_sim/streams.py``) decides when.

The four high-rate streams (ATTITUDE, GLOBAL_POSITION_INT and LOCAL_POSITION_NED at 10 Hz,
GPS_RAW_INT at 5 Hz: 35 of a vehicle's ~43 messages a sim second) also have a direct encoder,
``FAST_FRAMES``: the same field values packed straight into the MAVLink 2 frame (payload
struct, trailing zeros cut, header, CRC with the message's CRC extra) without building a
pymavlink message object, ~3x cheaper. Byte for byte the frame pymavlink packs
(tests/flight_sim/test_fast_frames.py); used only while not signing.
"""

from __future__ import annotations

import math
import operator
import struct
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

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


def _gps_raw_int_fields(ep: MavlinkVehicle) -> tuple[Any, ...]:
    v = ep.vehicle
    s = v.state
    speed_cms = int(math.hypot(s.v_north_mps, s.v_east_mps) * 100)
    cog_cdeg = int(math.degrees(math.atan2(s.v_east_mps, s.v_north_mps)) * 100) % 36000
    return (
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


def gps_raw_int(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    return ep.mav_out.gps_raw_int_encode(*_gps_raw_int_fields(ep))


def _attitude_fields(ep: MavlinkVehicle) -> tuple[Any, ...]:
    s = ep.vehicle.state
    return (
        time_boot_ms(ep),
        s.roll_rad,
        s.pitch_rad,
        wrap_pi(s.yaw_rad),
        s.roll_rate_rps,
        s.pitch_rate_rps,
        s.yaw_rate_rps,
    )


def attitude(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    return ep.mav_out.attitude_encode(*_attitude_fields(ep))


def _global_position_int_fields(ep: MavlinkVehicle) -> tuple[Any, ...]:
    v = ep.vehicle
    s = v.state
    heading_cdeg = int(math.degrees(s.yaw_rad) * 100) % 36000
    return (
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


def global_position_int(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    return ep.mav_out.global_position_int_encode(*_global_position_int_fields(ep))


def _local_position_ned_fields(ep: MavlinkVehicle) -> tuple[Any, ...]:
    s = ep.vehicle.state
    return (
        time_boot_ms(ep),
        s.north_m,
        s.east_m,
        s.down_m,
        s.v_north_mps,
        s.v_east_mps,
        s.v_down_mps,
    )


def local_position_ned(ep: MavlinkVehicle) -> mavlink2.MAVLink_message:
    return ep.mav_out.local_position_ned_encode(*_local_position_ned_fields(ep))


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


_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


class FastFrame:
    """Encoder of one message type straight to its unsigned MAVLink 2 frame (see the module
    docstring). ``fields(ep)`` gives the values in the order of the pymavlink ``*_encode``
    arguments; missing trailing ones (MAVLink 2 extension fields) are 0, as there."""

    __slots__ = (
        "_crc_extra",
        "_fields",
        "_id_high",
        "_id_low",
        "_order",
        "_payload",
        "msg_id",
        "n_fields",
    )

    def __init__(
        self, msg_class: type[mavlink2.MAVLink_message], fields: Callable[[MavlinkVehicle], tuple]
    ) -> None:
        names = list(msg_class.fieldnames)
        if any(msg_class.array_lengths):
            raise ValueError(f"{msg_class.msgname}: array fields are not supported")
        self.msg_id = msg_class.id
        self._id_low = msg_class.id & 0xFFFF
        self._id_high = msg_class.id >> 16
        self._crc_extra = bytes((msg_class.crc_extra,))
        self._payload = msg_class.unpacker
        # encode order -> wire order (MAVLink 2 sorts fields by size, extensions last), as a
        # C-level itemgetter (cheaper per frame than a list comprehension)
        order = tuple(names.index(n) for n in msg_class.ordered_fieldnames)
        if len(order) < 2:  # an itemgetter of one index returns the item, not a tuple
            raise ValueError(f"{msg_class.msgname}: fewer than two fields")
        self._order = operator.itemgetter(*order)
        self._fields = fields
        self.n_fields = len(names)

    def encode(self, mav: mavlink2.MAVLink, values: tuple) -> bytes:
        """The frame pymavlink's ``msg.pack(mav)`` gives for these values at ``mav.seq``."""
        if len(values) < self.n_fields:
            values = values + (0,) * (self.n_fields - len(values))
        payload = self._payload.pack(*self._order(values))
        payload = payload.rstrip(b"\0") or payload[:1]  # MAVLink 2 trims trailing zeros
        frame = _HEADER_V2.pack(
            253, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
            self._id_low, self._id_high,
        ) + payload  # fmt: skip
        return frame + _CRC.pack(_x25_crc(frame[1:] + self._crc_extra))

    def frame(self, ep: MavlinkVehicle) -> bytes:
        return self.encode(ep.mav_out, self._fields(ep))


# pymavlink's own CRC-16/MCRF4XX: fastcrc's when installed (as pymavlink uses it), else its
# pure-Python x25crc; the same checksum either way.
_FAST_CRC: Callable[[bytes, int], int] | None = getattr(mavlink2, "mcrf4xx", None)


def _x25_crc(data: bytes) -> int:
    if _FAST_CRC is not None:
        return _FAST_CRC(data, 0xFFFF)
    return int(mavlink2.x25crc(data).crc)  # pragma: no cover - pymavlink without fastcrc


FAST_FRAMES: dict[int, FastFrame] = {
    f.msg_id: f
    for f in (
        FastFrame(mavlink2.MAVLink_attitude_message, _attitude_fields),
        FastFrame(mavlink2.MAVLink_global_position_int_message, _global_position_int_fields),
        FastFrame(mavlink2.MAVLink_local_position_ned_message, _local_position_ned_fields),
        FastFrame(mavlink2.MAVLink_gps_raw_int_message, _gps_raw_int_fields),
    )
}
