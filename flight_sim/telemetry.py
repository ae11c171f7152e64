"""Telemetry messages: what the vehicle reports, read from its state. Pure reads of a
``MavlinkVehicle``; the stream scheduler (``flight_sim/streams.py``) decides when.

Each message is one *fields* function (its values in the order of pymavlink's ``*_encode``
arguments, or None when there is nothing to report now) and two ways to put them on the wire:

- ``BUILDERS``: the pymavlink message object, packed (and signed) by pymavlink;
- ``FAST_FRAMES``: a direct encoder to the MAVLink 2 frame (payload ``struct`` in wire order,
  trailing zeros cut, header, CRC-16/MCRF4XX with the message's CRC extra, and the signature on a
  signing link), several times cheaper than building and packing a message object. Byte for
  byte the frame pymavlink packs (tests/flight_sim/test_fast_frames.py); the streams use it.
"""

from __future__ import annotations

import binascii
import hashlib
import math
import operator
import struct
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

if TYPE_CHECKING:
    from flight_sim.mavlink_endpoint import MavlinkVehicle

M = mavutil.mavlink
_PI = math.pi
_TWO_PI = 2.0 * math.pi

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


Fields = tuple[Any, ...]
FieldsFn = Callable[["MavlinkVehicle"], Fields | None]

_BASE_MODE = (
    M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    | M.MAV_MODE_FLAG_GUIDED_ENABLED
)


def heartbeat_fields(ep: MavlinkVehicle) -> Fields:
    armed = ep.autopilot.armed
    base_mode = _BASE_MODE | M.MAV_MODE_FLAG_SAFETY_ARMED if armed else _BASE_MODE
    if ep.failed:
        status = M.MAV_STATE_CRITICAL
    else:
        status = M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
    profile = ep.profile
    return (
        M.MAV_TYPE_QUADROTOR,
        profile.autopilot_type,
        base_mode,
        profile.custom_mode(ep.mode),
        status,
        3,
    )


def sys_status_fields(ep: MavlinkVehicle) -> Fields:
    health = SENSORS if not ep.failed else 0
    if ep.fence.breached:
        health &= ~M.MAV_SYS_STATUS_GEOFENCE
    return (SENSORS, SENSORS, health, 100, 16000, -1, 100, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def gps_raw_int_fields(ep: MavlinkVehicle) -> Fields:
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
        0,  # the extension fields, at pymavlink's defaults
        0,
        0,
        0,
        0,
        0,
    )


def attitude_fields(ep: MavlinkVehicle) -> Fields:
    s = ep.vehicle.state
    return (
        int(ep.sim_time_s * 1000.0) & 0xFFFFFFFF,
        s.roll_rad,
        s.pitch_rad,
        (s.yaw_rad + _PI) % _TWO_PI - _PI,  # wrap_pi, written out (same float ops)
        s.roll_rate_rps,
        s.pitch_rate_rps,
        s.yaw_rate_rps,
    )


def global_position_int_fields(ep: MavlinkVehicle) -> Fields:
    v = ep.vehicle
    s = v.state
    return (
        int(ep.sim_time_s * 1000.0) & 0xFFFFFFFF,
        int(v.lat_deg * 1e7),
        int(v.lon_deg * 1e7),
        int(v.alt_m * 1000),
        int(-s.down_m * 1000),
        int(s.v_north_mps * 100),
        int(s.v_east_mps * 100),
        int(s.v_down_mps * 100),
        int(math.degrees(s.yaw_rad) * 100) % 36000,
    )


def local_position_ned_fields(ep: MavlinkVehicle) -> Fields:
    s = ep.vehicle.state
    return (
        int(ep.sim_time_s * 1000.0) & 0xFFFFFFFF,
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


def position_target_local_ned_fields(ep: MavlinkVehicle) -> Fields | None:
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
    return (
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


def extended_sys_state_fields(ep: MavlinkVehicle) -> Fields:
    return (M.MAV_VTOL_STATE_UNDEFINED, ep.landed_state)


def home_position_fields(ep: MavlinkVehicle) -> Fields:
    home = ep.vehicle.home
    return (
        int(home.lat_deg * 1e7),
        int(home.lon_deg * 1e7),
        int(home.alt_m * 1000),
        0.0,
        0.0,
        0.0,
        (1.0, 0.0, 0.0, 0.0),
        0.0,
        0.0,
        0.0,
        int(ep.sim_time_s * 1e6),
    )


def system_time_fields(ep: MavlinkVehicle) -> Fields:
    return (int(time.time() * 1e6), time_boot_ms(ep))


def autopilot_version_fields(ep: MavlinkVehicle) -> Fields:
    return (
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
        (0,) * 18,
    )


def mission_current_fields(ep: MavlinkVehicle) -> Fields:
    return ep.missions.mission_current_fields()


# message class and fields function of every message the streams (and REQUEST_MESSAGE) send
MESSAGES: dict[int, tuple[type[mavlink2.MAVLink_message], FieldsFn]] = {
    cls.id: (cls, fields)
    for cls, fields in (
        (mavlink2.MAVLink_heartbeat_message, heartbeat_fields),
        (mavlink2.MAVLink_sys_status_message, sys_status_fields),
        (mavlink2.MAVLink_gps_raw_int_message, gps_raw_int_fields),
        (mavlink2.MAVLink_attitude_message, attitude_fields),
        (mavlink2.MAVLink_global_position_int_message, global_position_int_fields),
        (mavlink2.MAVLink_local_position_ned_message, local_position_ned_fields),
        (mavlink2.MAVLink_position_target_local_ned_message, position_target_local_ned_fields),
        (mavlink2.MAVLink_extended_sys_state_message, extended_sys_state_fields),
        (mavlink2.MAVLink_home_position_message, home_position_fields),
        (mavlink2.MAVLink_system_time_message, system_time_fields),
        (mavlink2.MAVLink_autopilot_version_message, autopilot_version_fields),
        (mavlink2.MAVLink_mission_current_message, mission_current_fields),
    )
}

Builder = Callable[["MavlinkVehicle"], mavlink2.MAVLink_message | None]


def _builder(cls: type[mavlink2.MAVLink_message], fields: FieldsFn) -> Builder:
    def build(ep: MavlinkVehicle) -> mavlink2.MAVLink_message | None:
        values = fields(ep)
        return None if values is None else cls(*values)

    build.__name__ = cls.msgname.lower()
    return build


# A builder returns None when there is nothing to report now (the message is then not sent).
BUILDERS: dict[int, Builder] = {mid: _builder(cls, f) for mid, (cls, f) in MESSAGES.items()}


# --- direct MAVLink 2 encoding -----------------------------------------------------------------

# CRC-16/MCRF4XX (X.25 as MAVLink uses it: reflected poly 0x8408, init 0xFFFF), at C speed.
# fastcrc's when installed (pymavlink uses it too); else binascii.crc_hqx, the non-reflected
# CCITT CRC (poly 0x1021): the reflected CRC of some bytes is the bit-reversal of crc_hqx over
# the bit-reversed bytes, from the bit-reversed init (0xFFFF is its own). Checked against
# pymavlink's pure-Python x25crc in tests/flight_sim/test_fast_frames.py.
BIT_REVERSED = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def crc16_mcrf4xx_hqx(data: bytes) -> int:
    crc = binascii.crc_hqx(data.translate(BIT_REVERSED), 0xFFFF)
    return (BIT_REVERSED[crc & 0xFF] << 8) | BIT_REVERSED[crc >> 8]


_FASTCRC: Callable[[bytes], int] | None = getattr(mavlink2, "mcrf4xx", None)
crc16_mcrf4xx: Callable[[bytes], int] = (
    _FASTCRC if _FASTCRC is not None else crc16_mcrf4xx_hqx  # type: ignore[assignment]
)

# After the 0xFD magic: payload length, incompat flags (MAVLINK_IFLAG_SIGNED or 0), compat
# flags (0), sequence.
_HEAD = struct.Struct("<BBxB")
_LINK_STAMP = struct.Struct("<BQ")  # link id, timestamp (its low 6 bytes go on the wire)
_CRC = struct.Struct("<H")
_MAGIC_V2 = b"\xfd"

FrameEncoder = Callable[[Sequence[Any], int], bytes]


class FastFrame:
    """Encoder of one message type straight to its unsigned MAVLink 2 frame (see the module
    docstring). Values come in the order of the pymavlink ``*_encode`` arguments (``fields``);
    missing trailing ones (MAVLink 2 extension fields) are 0, as there; an array field is one
    sequence of its elements (bytes for uint8_t arrays), as there."""

    __slots__ = ("_crc_extra", "_id_bytes", "_payload", "_wire", "fields", "msg_id", "n_fields")

    def __init__(self, msg_class: type[mavlink2.MAVLink_message], fields: FieldsFn) -> None:
        names = list(msg_class.fieldnames)
        self.msg_id = msg_class.id
        self.fields = fields
        self.n_fields = len(names)
        self._id_bytes = msg_class.id.to_bytes(3, "little")
        self._crc_extra = bytes((msg_class.crc_extra,))
        self._payload = msg_class.unpacker
        # encode order -> wire order (MAVLink 2 sorts fields by size, extensions last)
        order = [names.index(n) for n in msg_class.ordered_fieldnames]
        lengths = dict(zip(msg_class.ordered_fieldnames, msg_class.array_lengths, strict=True))
        arrays = [(i, lengths[names[i]]) for i in order]
        self._wire: Callable[[Sequence[Any]], Sequence[Any]] | None
        if any(n for _, n in arrays):
            self._wire = _flattener(arrays)  # only HOME_POSITION and AUTOPILOT_VERSION here
        elif order == sorted(order):
            self._wire = None  # already in wire order
        else:  # a C-level itemgetter (out of order, so at least two fields)
            self._wire = operator.itemgetter(*order)

    def encoder(
        self,
        src_system: int,
        src_component: int,
        signing: mavlink2.MAVLinkSigning | None = None,
    ) -> FrameEncoder:
        """``encode(values, seq)`` -> the frame pymavlink packs for these values at sequence
        number ``seq`` on a link of ``src_system`` / ``src_component``. With ``signing`` (the
        link's pymavlink signing state, shared with its other sends), the signed frame, as
        pymavlink's ``sign_packet``: link id, 48-bit timestamp, the first 6 bytes of
        SHA-256(key + frame); the timestamp then advances by one."""
        pack = self._payload.pack
        wire = self._wire
        ids = bytes((src_system, src_component)) + self._id_bytes
        extra = self._crc_extra
        n_fields = self.n_fields
        head = _HEAD.pack
        flags = 0 if signing is None else mavlink2.MAVLINK_IFLAG_SIGNED
        crc = crc16_mcrf4xx
        crc_pack = _CRC.pack
        magic = _MAGIC_V2

        def unsigned(values: Sequence[Any], seq: int) -> bytes:
            if len(values) < n_fields:
                values = (*values, *(0,) * (n_fields - len(values)))
            # MAVLink 2 cuts trailing zero bytes, keeping at least one
            payload = pack(*values).rstrip(b"\0") or b"\0"
            body = head(len(payload), flags, seq) + ids + payload
            return magic + body + crc_pack(crc(body + extra))

        frame = unsigned
        if wire is not None:
            reorder = wire  # not None inside the closure either

            def unsigned_reordered(values: Sequence[Any], seq: int) -> bytes:
                if len(values) < n_fields:
                    values = (*values, *(0,) * (n_fields - len(values)))
                payload = pack(*reorder(values)).rstrip(b"\0") or b"\0"
                body = head(len(payload), flags, seq) + ids + payload
                return magic + body + crc_pack(crc(body + extra))

            frame = unsigned_reordered
        if signing is None:
            return frame
        state = signing
        link_stamp = _LINK_STAMP.pack
        sha256 = hashlib.sha256

        def signed(values: Sequence[Any], seq: int) -> bytes:
            out = frame(values, seq) + link_stamp(state.link_id, state.timestamp)[:7]
            state.timestamp += 1
            return out + sha256(state.secret_key + out).digest()[:6]

        return signed

    def encode(self, mav: mavlink2.MAVLink, values: Sequence[Any]) -> bytes:
        """The frame pymavlink's ``msg.pack(mav)`` gives for these values at ``mav.seq`` (signed
        while ``mav`` signs, advancing its signing timestamp as that does)."""
        signing = mav.signing if mav.signing.sign_outgoing else None
        return self.encoder(mav.srcSystem, mav.srcComponent, signing)(values, mav.seq)

    def frame(self, ep: MavlinkVehicle) -> bytes | None:
        """This message of ``ep`` now, at its link's sequence number; None: nothing to send."""
        values = self.fields(ep)
        return None if values is None else self.encode(ep.mav_out, values)


def _flattener(arrays: list[tuple[int, int]]) -> Callable[[Sequence[Any]], tuple[Any, ...]]:
    """Values in encode order -> the flat wire-order tuple (array fields element by element,
    the first ``length`` of them, as pymavlink's pack indexes them)."""

    def flat(values: Sequence[Any]) -> tuple[Any, ...]:
        out: list[Any] = []
        for i, length in arrays:
            if length:
                out.extend(values[i][k] for k in range(length))
            else:
                out.append(values[i])
        return tuple(out)

    return flat


FAST_FRAMES: dict[int, FastFrame] = {
    mid: FastFrame(cls, fields) for mid, (cls, fields) in MESSAGES.items()
}
