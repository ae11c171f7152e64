"""The vehicle side of MAVLink: one UDP endpoint per simulated vehicle (pymavlink, MAVLink 2).

A ``MavlinkVehicle`` owns a ``Vehicle`` (physics) and an ``Autopilot`` and maps MAVLink onto them:
telemetry streams timed in sim time, commands with COMMAND_ACK, position setpoints, modes in PX4 or
ArduPilot numbering, parameters, failsafes, geofence and optional signing. Every datagram goes
through a fresh parse; anything malformed is dropped and counted, never raised.
"""

from __future__ import annotations

import errno
import math
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from flight_sim.autopilot import Autopilot, Phase, Target, wrap_pi
from flight_sim.modes import HOLD_LIKE, TRACKING, Flavour, Mode, custom_mode, decode_mode
from flight_sim.vehicle import CONTROL_DT_S, Vehicle, VehicleFaultError

M = mavutil.mavlink
COMPONENT_ID = M.MAV_COMP_ID_AUTOPILOT1
FORCE_DISARM_MAGIC = 21196
# Seconds between the Unix epoch and the MAVLink signing epoch (2015-01-01).
SIGNING_EPOCH_S = 1420070400
MAX_PEERS = 8
MAX_DATAGRAMS_PER_POLL = 64
FAILSAFE_CHECK_S = 0.1
STATUSTEXT_MIN_INTERVAL_S = 1.0

# Default stream intervals in sim seconds (SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM change them).
DEFAULT_INTERVALS_S: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 0.2,
    M.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.1,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.5,
    M.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}
# REQUEST_DATA_STREAM's stream ids -> the messages they carry here.
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    M.MAV_DATA_STREAM_POSITION: (
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_HOME_POSITION),
}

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
)
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
)

# Type-mask groups (pymavlink's named bits).
TM_POS = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
)
TM_VEL = (
    M.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
)
TM_ACC = (
    M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)
LOCAL_FRAMES = frozenset(
    {
        M.MAV_FRAME_LOCAL_NED,
        M.MAV_FRAME_LOCAL_OFFSET_NED,
        M.MAV_FRAME_BODY_OFFSET_NED,
        M.MAV_FRAME_BODY_NED,
    }
)
GLOBAL_AMSL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
GLOBAL_RELATIVE_FRAMES = frozenset(
    {M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
)

GCS_LOSS_ACTIONS = {"none": 0, "hold": 1, "rtl": 2, "land": 3}


def load_signing_key(path: str) -> bytes:
    """A 32-byte MAVLink 2 signing key: a file of 64 hex characters (whitespace ignored) or
    exactly 32 raw bytes."""
    with open(path, "rb") as handle:
        data = handle.read()
    text = b"".join(data.split())
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            pass
    if len(data) == 32:
        return data
    raise ValueError(
        f"--signing-key {path!r}: expected 64 hex characters or 32 raw bytes, got {len(data)} bytes"
    )


@dataclass(slots=True)
class Fence:
    """An axis-aligned box in one vehicle's home NED frame, with an altitude band above home."""

    north_min_m: float
    north_max_m: float
    east_min_m: float
    east_max_m: float
    alt_min_m: float
    alt_max_m: float

    def clamp(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        return (
            min(max(north_m, self.north_min_m), self.north_max_m),
            min(max(east_m, self.east_min_m), self.east_max_m),
            -min(max(-down_m, self.alt_min_m), self.alt_max_m),
        )


@dataclass(slots=True)
class Counters:
    """What the endpoint received and what it dropped, by reason."""

    datagrams: int = 0
    messages: int = 0
    malformed: int = 0  # bad CRC, truncated, bad prefix, unknown message id, parser errors
    bad_signature: int = 0  # unsigned or wrongly signed while a key is set
    wrong_target: int = 0
    rejected_setpoints: int = 0
    commands: int = 0
    unsupported_commands: int = 0
    fence_clamps: int = 0
    send_errors: int = 0


@dataclass
class Params:
    """Parameters a ground station can list/read/set (PX4-style names for both flavours)."""

    takeoff_alt_m: float = 2.5
    rtl_alt_m: float = 30.0
    offboard_loss_timeout_s: float = 1.0
    gcs_loss_timeout_s: float = 5.0
    gcs_loss_action: int = GCS_LOSS_ACTIONS["hold"]


@dataclass
class EndpointConfig:
    system_id: int
    bind_host: str = "127.0.0.1"
    bind_port: int = 0
    targets: list[tuple[str, int]] = field(default_factory=list)
    flavour: Flavour = Flavour.PX4
    signing_key: bytes | None = None
    fence: Fence | None = None


@dataclass(slots=True)
class _ParamSpec:
    get: Callable[[], float]
    set: Callable[[float], None]
    low: float
    high: float
    is_int: bool = False


class MavlinkVehicle:
    """One simulated vehicle behind one UDP socket."""

    def __init__(
        self,
        vehicle: Vehicle,
        config: EndpointConfig,
        autopilot: Autopilot | None = None,
        params: Params | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.config = config
        self.flavour = config.flavour
        self.system_id = config.system_id
        self.autopilot = autopilot if autopilot is not None else Autopilot()
        self.params = params if params is not None else Params()
        self.autopilot.rtl_altitude_m = self.params.rtl_alt_m
        self.counters = Counters()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        try:
            self.sock.bind((config.bind_host, config.bind_port))
        except OSError as exc:
            self.sock.close()
            raise OSError(
                exc.errno, f"cannot bind {config.bind_host}:{config.bind_port}: {exc.strerror}"
            ) from exc
        self.address = self.sock.getsockname()
        self._targets = list(config.targets)
        self._peers: list[tuple[str, int]] = []
        self._destinations = list(self._targets)
        self.mav_out = mavlink2.MAVLink(None, srcSystem=self.system_id, srcComponent=COMPONENT_ID)
        self.mav_in = mavlink2.MAVLink(None, srcSystem=self.system_id, srcComponent=COMPONENT_ID)
        self.mav_in.robust_parsing = True
        if config.signing_key is not None:
            now_ts = int((time.time() - SIGNING_EPOCH_S) * 100_000)
            for mav in (self.mav_out, self.mav_in):
                mav.signing.secret_key = config.signing_key
                mav.signing.timestamp = now_ts
                mav.signing.link_id = 0
            self.mav_out.signing.sign_outgoing = True

        self.mode = Mode.HOLD
        self.failed = False
        self.sim_time_s = 0.0
        self._intervals_s = dict(DEFAULT_INTERVALS_S)
        self._next_due_s = dict.fromkeys(self._intervals_s, 0.0)
        self._next_any_due_s = 0.0
        self._next_failsafe_check_s = 0.0
        self._last_setpoint_s = -math.inf
        self._setpoint: Target | None = None
        self._last_gcs_heartbeat_s: float | None = None
        self._gcs_lost = False
        self._offboard_lost_reported = False
        self._last_statustext_s: dict[str, float] = {}
        self._param_specs = self._build_param_specs()
        self._param_names = list(self._param_specs)
        self._landed_state = M.MAV_LANDED_STATE_ON_GROUND
        if vehicle.airborne_start:
            self.autopilot.update(CONTROL_DT_S, vehicle.state)
            self.autopilot.start_airborne()

    # --- sockets --------------------------------------------------------------------------
    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    def _send(self, msg: mavlink2.MAVLink_message) -> None:
        mav = self.mav_out
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        sendto = self.sock.sendto
        for dest in self._destinations:
            try:
                sendto(buf, dest)
            except OSError:
                # Nobody listening (ICMP port unreachable) or a full buffer: telemetry is lossy.
                self.counters.send_errors += 1

    def statustext(self, severity: int, text: str, key: str | None = None) -> None:
        """Send a STATUSTEXT; with ``key``, at most one per STATUSTEXT_MIN_INTERVAL_S sim s."""
        if key is not None:
            last = self._last_statustext_s.get(key, -math.inf)
            if self.sim_time_s - last < STATUSTEXT_MIN_INTERVAL_S:
                return
            self._last_statustext_s[key] = self.sim_time_s
        self._send(self.mav_out.statustext_encode(severity, text[:50].encode("ascii", "replace")))

    def poll_input(self) -> None:
        """Read and handle every datagram waiting on the socket."""
        recv = self.sock.recvfrom
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = recv(2048)
            except BlockingIOError:
                return
            except OSError as exc:
                if exc.errno in (errno.ECONNREFUSED, errno.EAGAIN):
                    continue
                return
            self.handle_datagram(data, addr)

    def handle_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        """Parse one datagram and act on every valid message in it; never raises."""
        c = self.counters
        c.datagrams += 1
        mav = self.mav_in
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # any parser failure is a malformed datagram
            msgs = []
        truncated = mav.buf_len() > 0
        # A truncated message must not leak into the next datagram.
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        if not msgs or truncated:
            c.malformed += 1
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                reason = getattr(msg, "reason", "")
                if "signature" in str(reason).lower():
                    c.bad_signature += 1
                else:
                    c.malformed += 1
                continue
            c.messages += 1
            self._learn_peer(addr)
            try:
                self._dispatch(msg)
            except Exception as exc:  # a bad field value must not stop the vehicle
                c.malformed += 1
                self.statustext(
                    M.MAV_SEVERITY_WARNING, f"input error: {type(exc).__name__}", key="input-error"
                )

    def _learn_peer(self, addr: tuple[str, int]) -> None:
        if addr in self._peers or addr in self._targets or len(self._peers) >= MAX_PEERS:
            return
        self._peers.append(addr)
        self._destinations = self._targets + self._peers

    # --- dispatch -------------------------------------------------------------------------
    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        ok = target_system in (0, self.system_id) and (
            target_component is None or target_component in (0, COMPONENT_ID)
        )
        if not ok:
            self.counters.wrong_target += 1
        return ok

    def _dispatch(self, msg: mavlink2.MAVLink_message) -> None:
        msg_id = msg.get_msgId()
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            if (msg.get_srcSystem(), msg.get_srcComponent()) != (self.system_id, COMPONENT_ID):
                self._last_gcs_heartbeat_s = self.sim_time_s
                if self._gcs_lost:
                    self._gcs_lost = False
                    self.statustext(M.MAV_SEVERITY_INFO, "GCS link regained")
        elif msg_id == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            if self._for_us(msg.target_system):
                self._handle_local_setpoint(msg)
        elif msg_id == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT:
            if self._for_us(msg.target_system):
                self._handle_global_setpoint(msg)
        elif msg_id == M.MAVLINK_MSG_ID_COMMAND_LONG:
            if self._for_us(msg.target_system, msg.target_component):
                params = (
                    msg.param1,
                    msg.param2,
                    msg.param3,
                    msg.param4,
                    msg.param5,
                    msg.param6,
                    msg.param7,
                )
                self._handle_command(msg, msg.command, params, None)
        elif msg_id == M.MAVLINK_MSG_ID_COMMAND_INT:
            if self._for_us(msg.target_system, msg.target_component):
                params = (
                    msg.param1,
                    msg.param2,
                    msg.param3,
                    msg.param4,
                    msg.x * 1e-7,
                    msg.y * 1e-7,
                    msg.z,
                )
                self._handle_command(msg, msg.command, params, msg.frame)
        elif msg_id == M.MAVLINK_MSG_ID_SET_MODE:
            if self._for_us(msg.target_system):
                mode = decode_mode(self.flavour, msg.custom_mode)
                ok = mode is not None and self.set_mode(mode)
                result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED
                self._ack(msg, M.MAVLINK_MSG_ID_SET_MODE, result)
        elif msg_id == M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM:
            if self._for_us(msg.target_system, msg.target_component):
                self._handle_data_stream(msg.req_stream_id, msg.req_message_rate, msg.start_stop)
        elif msg_id == M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            if self._for_us(msg.target_system, msg.target_component):
                for index in range(len(self._param_names)):
                    self._send_param(index)
        elif msg_id == M.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if self._for_us(msg.target_system, msg.target_component):
                self._handle_param_read(msg)
        elif msg_id == M.MAVLINK_MSG_ID_PARAM_SET:
            if self._for_us(msg.target_system, msg.target_component):
                self._handle_param_set(msg)
        elif msg_id == M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST and self._for_us(
            msg.target_system, msg.target_component
        ):
            # No missions here: an empty list keeps ground stations from retrying.
            self._send(
                self.mav_out.mission_count_encode(
                    msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type
                )
            )

    # --- modes ----------------------------------------------------------------------------
    def setpoints_streaming(self) -> bool:
        return self.sim_time_s - self._last_setpoint_s <= self.params.offboard_loss_timeout_s

    def set_mode(self, mode: Mode) -> bool:
        """Switch mode and start what it means. False if the vehicle refuses it."""
        ap = self.autopilot
        if mode not in (custom_mode_table := _modes_of(self.flavour)):
            return False
        del custom_mode_table
        airborne = ap.armed and not self.vehicle.state.on_ground
        if mode is Mode.OFFBOARD:
            if not self.setpoints_streaming() or self._setpoint is None:
                self.statustext(M.MAV_SEVERITY_WARNING, "offboard refused: no setpoints")
                return False
            self._offboard_lost_reported = False
            if ap.armed:
                ap.track(self._setpoint)
        elif mode is Mode.GUIDED:
            if airborne:
                ap.hold()
                if self._setpoint is not None and self.setpoints_streaming():
                    ap.track(self._setpoint)
        elif mode in HOLD_LIKE:
            if ap.armed:
                ap.hold()
        elif mode is Mode.TAKEOFF:
            if ap.armed and self.vehicle.state.on_ground:
                ap.takeoff(self._takeoff_height_m(self.params.takeoff_alt_m))
        elif mode is Mode.LAND:
            if airborne:
                ap.land()
            elif ap.armed:
                ap.disarm()
        elif mode is Mode.RTL:
            if airborne:
                ap.return_to_launch()
            elif ap.armed:
                ap.disarm()
        self.mode = mode
        return True

    def _takeoff_height_m(self, height_m: float) -> float:
        fence = self.config.fence
        if fence is not None and height_m > fence.alt_max_m:
            self._fence_report()
            return fence.alt_max_m
        return height_m

    # --- commands -------------------------------------------------------------------------
    def _ack(self, msg: mavlink2.MAVLink_message, command: int, result: int) -> None:
        self._send(
            self.mav_out.command_ack_encode(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _handle_command(
        self,
        msg: mavlink2.MAVLink_message,
        command: int,
        p: tuple[float, ...],
        frame: int | None,
    ) -> None:
        self.counters.commands += 1
        result = self._command_result(command, p, frame)
        if result is None:
            self.counters.unsupported_commands += 1
            result = M.MAV_RESULT_UNSUPPORTED
        self._ack(msg, command, result)

    def _command_result(self, command: int, p: tuple[float, ...], frame: int | None) -> int | None:
        ap = self.autopilot
        state = self.vehicle.state
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                if ap.armed:
                    return M.MAV_RESULT_ACCEPTED
                if self.failed or self.mode in (Mode.LAND, Mode.RTL) or not ap.arm():
                    return M.MAV_RESULT_DENIED
                self._on_armed()
                return M.MAV_RESULT_ACCEPTED
            if p[0] == 0.0:
                return (
                    M.MAV_RESULT_ACCEPTED
                    if ap.disarm(force=p[1] == FORCE_DISARM_MAGIC)
                    else M.MAV_RESULT_DENIED
                )
            return M.MAV_RESULT_DENIED
        if command == M.MAV_CMD_DO_SET_MODE:
            if not (int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                return M.MAV_RESULT_DENIED
            if self.flavour is Flavour.PX4:
                mode = decode_mode(self.flavour, int(p[1]), int(p[2]))
            else:
                mode = decode_mode(self.flavour, int(p[1]))
            return (
                M.MAV_RESULT_ACCEPTED
                if mode is not None and self.set_mode(mode)
                else M.MAV_RESULT_DENIED
            )
        if command == M.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6])
        if command == M.MAV_CMD_NAV_LAND:
            return M.MAV_RESULT_ACCEPTED if self.set_mode(Mode.LAND) else M.MAV_RESULT_DENIED
        if command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return M.MAV_RESULT_ACCEPTED if self.set_mode(Mode.RTL) else M.MAV_RESULT_DENIED
        if command == M.MAV_CMD_DO_REPOSITION:
            return self._reposition(p, frame)
        if command == M.MAV_CMD_DO_CHANGE_SPEED:
            if math.isfinite(p[1]) and p[1] > 0.0:
                ap.gains.max_speed_h_mps = min(p[1], 20.0)
                return M.MAV_RESULT_ACCEPTED
            return M.MAV_RESULT_ACCEPTED if p[1] == -1.0 else M.MAV_RESULT_DENIED
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(int(p[0]), p[1])
        if command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(p[0])
            interval_s = self._intervals_s.get(msg_id)
            interval_us = (
                0
                if msg_id not in DEFAULT_INTERVALS_S
                else (-1 if interval_s is None else int(interval_s * 1e6))
            )
            self._send(self.mav_out.message_interval_encode(msg_id, interval_us))
            return M.MAV_RESULT_ACCEPTED
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            return M.MAV_RESULT_ACCEPTED if self.send_message(int(p[0])) else M.MAV_RESULT_DENIED
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return M.MAV_RESULT_ACCEPTED
        del state
        return None

    def _on_armed(self) -> None:
        ap = self.autopilot
        if self.mode is Mode.OFFBOARD and self._setpoint is not None:
            ap.track(self._setpoint)
        elif self.mode is Mode.TAKEOFF:
            ap.takeoff(self._takeoff_height_m(self.params.takeoff_alt_m))

    def _takeoff(self, alt_param: float) -> int:
        ap = self.autopilot
        if not ap.armed or self.failed:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if not self.vehicle.state.on_ground:
            return M.MAV_RESULT_DENIED
        home_alt_m = self.vehicle.home.alt_m
        if self.flavour is Flavour.PX4:
            # PX4: param 7 is AMSL; NaN means the MIS_TAKEOFF_ALT parameter.
            height_m = (
                alt_param - home_alt_m if math.isfinite(alt_param) else (self.params.takeoff_alt_m)
            )
        else:
            if self.mode is not Mode.GUIDED:
                return M.MAV_RESULT_DENIED
            height_m = alt_param if math.isfinite(alt_param) else self.params.takeoff_alt_m
        if not 0.5 <= height_m <= 5000.0:
            return M.MAV_RESULT_DENIED
        ap.takeoff(self._takeoff_height_m(height_m))
        if self.flavour is Flavour.PX4:
            self.mode = Mode.TAKEOFF
        return M.MAV_RESULT_ACCEPTED

    def _reposition(self, p: tuple[float, ...], frame: int | None) -> int:
        ap = self.autopilot
        state = self.vehicle.state
        if not ap.armed or state.on_ground or self.failed:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        lat_deg, lon_deg, alt = p[4], p[5], p[6]
        north_m, east_m, down_m = state.north_m, state.east_m, state.down_m
        if (
            math.isfinite(lat_deg)
            and math.isfinite(lon_deg)
            and not (lat_deg == 0 and lon_deg == 0)
        ):
            if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
                return M.MAV_RESULT_DENIED
            amsl = frame is None or frame in GLOBAL_AMSL_FRAMES
            if frame is not None and not amsl and frame not in GLOBAL_RELATIVE_FRAMES:
                return M.MAV_RESULT_DENIED
            alt_amsl_m = (
                (alt if amsl else alt + self.vehicle.home.alt_m)
                if math.isfinite(alt)
                else self.vehicle.alt_m
            )
            north_m, east_m, down_m = self.vehicle.frame.ned_from_geodetic(
                lat_deg, lon_deg, alt_amsl_m
            )
        elif math.isfinite(alt):
            amsl = frame is None or frame in GLOBAL_AMSL_FRAMES
            down_m = -(alt - self.vehicle.home.alt_m) if amsl else -alt
        yaw_rad = math.radians(p[3]) if math.isfinite(p[3]) else state.yaw_rad
        target = self._fenced(
            Target(north_m=north_m, east_m=east_m, down_m=down_m, yaw_rad=yaw_rad)
        )
        self.mode = Mode.HOLD if self.flavour is Flavour.PX4 else Mode.GUIDED
        ap.track(target)
        return M.MAV_RESULT_ACCEPTED

    # --- setpoints ------------------------------------------------------------------------
    def _reject_setpoint(self, why: str) -> None:
        self.counters.rejected_setpoints += 1
        self.statustext(M.MAV_SEVERITY_WARNING, f"setpoint rejected: {why}", key="setpoint")

    def _handle_local_setpoint(self, msg: mavlink2.MAVLink_message) -> None:
        frame = msg.coordinate_frame
        if frame not in LOCAL_FRAMES:
            self._reject_setpoint(f"frame {frame}")
            return
        target = self._target_from_mask(
            msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), msg.yaw, msg.yaw_rate
        )
        if target is None:
            return
        state = self.vehicle.state
        if frame in (M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_NED):
            cos_y, sin_y = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
            if target.north_m is not None and target.east_m is not None:
                fwd, right = target.north_m, target.east_m
                target.north_m = state.north_m + fwd * cos_y - right * sin_y
                target.east_m = state.east_m + fwd * sin_y + right * cos_y
            fwd, right = target.v_north_mps, target.v_east_mps
            target.v_north_mps = fwd * cos_y - right * sin_y
            target.v_east_mps = fwd * sin_y + right * cos_y
            if target.down_m is not None:
                target.down_m += state.down_m
        elif frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
            if target.north_m is not None and target.east_m is not None:
                target.north_m += state.north_m
                target.east_m += state.east_m
            if target.down_m is not None:
                target.down_m += state.down_m
        self._accept_setpoint(target)

    def _handle_global_setpoint(self, msg: mavlink2.MAVLink_message) -> None:
        frame = msg.coordinate_frame
        if frame not in GLOBAL_AMSL_FRAMES and frame not in GLOBAL_RELATIVE_FRAMES:
            self._reject_setpoint(f"frame {frame}")
            return
        mask = msg.type_mask
        position = (math.nan, math.nan, math.nan)
        if (mask & TM_POS) != TM_POS:
            lat_deg, lon_deg = msg.lat_int * 1e-7, msg.lon_int * 1e-7
            if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
                self._reject_setpoint("lat/lon out of range")
                return
            alt_amsl_m = (
                msg.alt if frame in GLOBAL_AMSL_FRAMES else msg.alt + self.vehicle.home.alt_m
            )
            if math.isfinite(alt_amsl_m):
                position = self.vehicle.frame.ned_from_geodetic(lat_deg, lon_deg, alt_amsl_m)
        target = self._target_from_mask(
            mask, position, (msg.vx, msg.vy, msg.vz), msg.yaw, msg.yaw_rate
        )
        if target is not None:
            self._accept_setpoint(target)

    def _target_from_mask(
        self,
        mask: int,
        position: tuple[float, float, float],
        velocity: tuple[float, float, float],
        yaw_rad: float,
        yaw_rate_rps: float,
    ) -> Target | None:
        """A Target for the type mask, or None (rejected) for what cannot be honoured."""
        pos_bits = mask & TM_POS
        vel_bits = mask & TM_VEL
        if (mask & TM_ACC) != TM_ACC:
            self._reject_setpoint("acceleration/force not supported")
            return None
        xy_pos = pos_bits & (
            M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
        )
        xy_vel = vel_bits & (
            M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
        )
        # Each axis pair needs both or neither; an axis needs a position or a velocity.
        if xy_pos not in (
            0,
            M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
        ):
            self._reject_setpoint("x and y must be set together")
            return None
        if xy_vel not in (
            0,
            M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
        ):
            self._reject_setpoint("vx and vy must be set together")
            return None
        use_xy = xy_pos == 0
        use_z = not (pos_bits & M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
        use_vxy = xy_vel == 0
        use_vz = not (vel_bits & M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
        if not (use_xy or use_vxy) or not (use_z or use_vz):
            self._reject_setpoint("each axis needs a position or a velocity")
            return None
        used = []
        if use_xy:
            used += position[:2]
        if use_z:
            used.append(position[2])
        if use_vxy:
            used += velocity[:2]
        if use_vz:
            used.append(velocity[2])
        use_yaw = not (mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
        use_yaw_rate = not (mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE) and not use_yaw
        if use_yaw:
            used.append(yaw_rad)
        if use_yaw_rate:
            used.append(yaw_rate_rps)
        if not all(math.isfinite(v) and abs(v) < 1e7 for v in used):
            self._reject_setpoint("non-finite or huge value")
            return None
        return Target(
            north_m=position[0] if use_xy else None,
            east_m=position[1] if use_xy else None,
            down_m=position[2] if use_z else None,
            v_north_mps=velocity[0] if use_vxy else 0.0,
            v_east_mps=velocity[1] if use_vxy else 0.0,
            v_down_mps=velocity[2] if use_vz else 0.0,
            yaw_rad=wrap_pi(yaw_rad) if use_yaw else None,
            yaw_rate_rps=yaw_rate_rps if use_yaw_rate else None,
        )

    def _accept_setpoint(self, target: Target) -> None:
        if target.yaw_rad is None and target.yaw_rate_rps is None:
            target.yaw_rad = self.vehicle.state.yaw_rad
        target = self._fenced(target)
        self._setpoint = target
        self._last_setpoint_s = self.sim_time_s
        if self.mode in TRACKING and self.autopilot.armed and not self.failed:
            if self.mode is Mode.GUIDED and self.vehicle.state.on_ground:
                return  # ArduPilot: a landed copter takes off with NAV_TAKEOFF first
            self.autopilot.track(target)

    # --- geofence -------------------------------------------------------------------------
    def _fence_report(self) -> None:
        self.counters.fence_clamps += 1
        self.statustext(M.MAV_SEVERITY_WARNING, "geofence: target clamped", key="fence")

    def _fenced(self, target: Target) -> Target:
        fence = self.config.fence
        if fence is None:
            return target
        clamped = False
        if target.north_m is not None and target.east_m is not None:
            n, e, _ = fence.clamp(target.north_m, target.east_m, 0.0)
            clamped = (n, e) != (target.north_m, target.east_m)
            target.north_m, target.east_m = n, e
        if target.down_m is not None:
            _, _, d = fence.clamp(0.0, 0.0, target.down_m)
            clamped = clamped or d != target.down_m
            target.down_m = d
        if clamped:
            self._fence_report()
        return target

    def _fence_velocity(self) -> None:
        """Velocity targets: stop the components that would leave the box."""
        fence = self.config.fence
        target = self.autopilot.target
        if fence is None or self.autopilot.phase is not Phase.TRACK:
            return
        s = self.vehicle.state
        clamped = False
        if target.north_m is None:
            if (s.north_m >= fence.north_max_m and target.v_north_mps > 0) or (
                s.north_m <= fence.north_min_m and target.v_north_mps < 0
            ):
                target.v_north_mps = 0.0
                clamped = True
            if (s.east_m >= fence.east_max_m and target.v_east_mps > 0) or (
                s.east_m <= fence.east_min_m and target.v_east_mps < 0
            ):
                target.v_east_mps = 0.0
                clamped = True
        if target.down_m is None:
            alt_m = -s.down_m
            if (alt_m >= fence.alt_max_m and target.v_down_mps < 0) or (
                alt_m <= fence.alt_min_m and target.v_down_mps > 0
            ):
                target.v_down_mps = 0.0
                clamped = True
        if clamped:
            self._fence_report()

    # --- streams and parameters -----------------------------------------------------------
    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id not in DEFAULT_INTERVALS_S or not math.isfinite(interval_us):
            return M.MAV_RESULT_DENIED
        if interval_us == -1:
            self._intervals_s.pop(msg_id, None)
            self._next_due_s.pop(msg_id, None)
        elif interval_us == 0:
            self._set_stream(msg_id, DEFAULT_INTERVALS_S[msg_id])
        elif interval_us > 0:
            self._set_stream(msg_id, max(interval_us * 1e-6, CONTROL_DT_S))
        else:
            return M.MAV_RESULT_DENIED
        return M.MAV_RESULT_ACCEPTED

    def _set_stream(self, msg_id: int, interval_s: float) -> None:
        self._intervals_s[msg_id] = interval_s
        self._next_due_s[msg_id] = self.sim_time_s
        self._next_any_due_s = self.sim_time_s

    def _handle_data_stream(self, stream_id: int, rate_hz: int, start: int) -> None:
        ids = (
            DEFAULT_INTERVALS_S.keys()
            if stream_id == M.MAV_DATA_STREAM_ALL
            else (DATA_STREAMS.get(stream_id, ()))
        )
        for msg_id in ids:
            if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
                continue  # the heartbeat is not a data stream
            if start and rate_hz > 0:
                self._set_stream(msg_id, max(1.0 / rate_hz, CONTROL_DT_S))
            else:
                self._intervals_s.pop(msg_id, None)
                self._next_due_s.pop(msg_id, None)

    def _build_param_specs(self) -> dict[str, _ParamSpec]:
        g = self.autopilot.gains
        pr = self.params

        def attr(obj: object, name: str, low: float, high: float, is_int: bool = False):
            def setter(value: float) -> None:
                setattr(obj, name, int(value) if is_int else value)
                if name == "rtl_alt_m":
                    self.autopilot.rtl_altitude_m = value

            return _ParamSpec(lambda: float(getattr(obj, name)), setter, low, high, is_int)

        def cm_per_s(obj: object, name: str, low_m_s: float, high_m_s: float) -> _ParamSpec:
            # ArduPilot's WPNAV_SPEED is in cm/s; it sets the same limit as MPC_XY_VEL_MAX
            return _ParamSpec(
                lambda: 100.0 * float(getattr(obj, name)),
                lambda value: setattr(obj, name, value / 100.0),
                100.0 * low_m_s,
                100.0 * high_m_s,
                False,
            )

        return {
            "MPC_XY_VEL_MAX": attr(g, "max_speed_h_mps", 0.5, 20.0),
            "WPNAV_SPEED": cm_per_s(g, "max_speed_h_mps", 0.5, 20.0),
            "MPC_Z_VEL_MAX_UP": attr(g, "max_speed_up_mps", 0.5, 8.0),
            "MPC_Z_VEL_MAX_DN": attr(g, "max_speed_down_mps", 0.5, 4.0),
            "MPC_TILTMAX_AIR": attr(g, "max_tilt_deg", 5.0, 45.0),
            "MPC_ACC_HOR_MAX": attr(g, "max_accel_h_mps2", 0.5, 8.0),
            "MPC_LAND_SPEED": attr(g, "land_speed_mps", 0.2, 2.0),
            "MPC_TKO_SPEED": attr(g, "takeoff_speed_mps", 0.3, 5.0),
            "MPC_XY_P": attr(g, "pos_p_h", 0.0, 3.0),
            "MPC_Z_P": attr(g, "pos_p_v", 0.0, 3.0),
            "MPC_XY_VEL_P_ACC": attr(g, "vel_p_h", 0.0, 6.0),
            "MPC_XY_VEL_I_ACC": attr(g, "vel_i_h", 0.0, 3.0),
            "MPC_Z_VEL_P_ACC": attr(g, "vel_p_v", 0.0, 10.0),
            "MPC_Z_VEL_I_ACC": attr(g, "vel_i_v", 0.0, 5.0),
            "MC_ROLL_P": attr(g, "att_p", 0.0, 12.0),
            "MC_YAW_P": attr(g, "yaw_p", 0.0, 5.0),
            "MPC_THR_HOVER": attr(g, "hover_throttle", 0.1, 0.8),
            "MIS_TAKEOFF_ALT": attr(pr, "takeoff_alt_m", 0.5, 1000.0),
            "RTL_RETURN_ALT": attr(pr, "rtl_alt_m", 2.0, 1000.0),
            "COM_OF_LOSS_T": attr(pr, "offboard_loss_timeout_s", 0.1, 60.0),
            "COM_DL_LOSS_T": attr(pr, "gcs_loss_timeout_s", 0.5, 300.0),
            "NAV_DLL_ACT": attr(pr, "gcs_loss_action", 0, 3, is_int=True),
        }

    def _send_param(self, index: int) -> None:
        name = self._param_names[index]
        spec = self._param_specs[name]
        value = spec.get()
        if spec.is_int:
            param_type = M.MAV_PARAM_TYPE_INT32
            if self.flavour is Flavour.PX4:
                # PX4 sends integer parameters bytewise in the float field.
                value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        else:
            param_type = M.MAV_PARAM_TYPE_REAL32
        self._send(
            self.mav_out.param_value_encode(
                name.encode("ascii"), value, param_type, len(self._param_names), index
            )
        )

    def _decode_param_value(self, spec: _ParamSpec, value: float, param_type: int) -> float:
        if spec.is_int and self.flavour is Flavour.PX4 and param_type == M.MAV_PARAM_TYPE_INT32:
            return float(struct.unpack("<i", struct.pack("<f", value))[0])
        return value

    def _handle_param_read(self, msg: mavlink2.MAVLink_message) -> None:
        name = _param_name(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index < len(self._param_names):
                self._send_param(msg.param_index)
        elif name in self._param_specs:
            self._send_param(self._param_names.index(name))

    def _handle_param_set(self, msg: mavlink2.MAVLink_message) -> None:
        name = _param_name(msg.param_id)
        spec = self._param_specs.get(name)
        if spec is None:
            self.statustext(M.MAV_SEVERITY_WARNING, f"unknown parameter {name[:30]}")
            return
        value = self._decode_param_value(spec, msg.param_value, msg.param_type)
        if math.isfinite(value) and spec.low <= value <= spec.high:
            spec.set(value)
        else:
            self.statustext(
                M.MAV_SEVERITY_WARNING, f"{name}: {value:g} outside [{spec.low:g}, {spec.high:g}]"
            )
        self._send_param(self._param_names.index(name))

    def send_message(self, msg_id: int) -> bool:
        """Send one message now (REQUEST_MESSAGE and the streams). False if not available."""
        builder = _BUILDERS.get(msg_id)
        if builder is None:
            return False
        self._send(builder(self))
        return True

    # --- the tick -------------------------------------------------------------------------
    def step(self) -> None:
        """One control tick: autopilot, physics, then failsafes, events and due telemetry."""
        if not self.failed:
            vehicle = self.vehicle
            try:
                vehicle.set_motors(self.autopilot.update(CONTROL_DT_S, vehicle.state))
                vehicle.step()
            except VehicleFaultError as exc:
                self.failed = True
                self.autopilot.reset()
                self.statustext(M.MAV_SEVERITY_CRITICAL, f"physics fault: {exc}"[:50])
        self.sim_time_s += CONTROL_DT_S
        now = self.sim_time_s
        if now >= self._next_failsafe_check_s:
            self._next_failsafe_check_s = now + FAILSAFE_CHECK_S
            self._check_events_and_failsafes()
        if now >= self._next_any_due_s:
            self._send_due_streams(now)

    def _send_due_streams(self, now: float) -> None:
        next_any = math.inf
        due = self._next_due_s
        for msg_id, interval_s in self._intervals_s.items():
            t = due[msg_id]
            if now >= t:
                self.send_message(msg_id)
                # Keep the phase, but do not burst after a pause.
                t = t + interval_s if now - t < interval_s else now + interval_s
                due[msg_id] = t
            next_any = min(next_any, t)
        self._next_any_due_s = next_any

    def _check_events_and_failsafes(self) -> None:
        ap = self.autopilot
        events = ap.pop_events()
        if events.takeoff_complete and self.flavour is Flavour.PX4 and self.mode is Mode.TAKEOFF:
            self.mode = Mode.HOLD
        if events.landed:
            self.statustext(M.MAV_SEVERITY_INFO, "landed, disarmed")
            if self.flavour is Flavour.PX4:
                self.mode = Mode.HOLD
        self._update_landed_state()
        airborne = ap.armed and not self.vehicle.state.on_ground
        # Offboard: setpoints stopped -> hold.
        if self.mode is Mode.OFFBOARD and not self.setpoints_streaming():
            if ap.armed:
                ap.hold()
            self.mode = Mode.HOLD
            self.statustext(M.MAV_SEVERITY_WARNING, "offboard setpoints lost: hold")
        # ArduPilot GUIDED: velocity targets expire (position targets persist).
        if (
            self.mode is Mode.GUIDED
            and ap.phase is Phase.TRACK
            and ap.target.north_m is None
            and not self.setpoints_streaming()
        ):
            ap.hold()
        # GCS / controller heartbeat lost.
        last = self._last_gcs_heartbeat_s
        if (
            last is not None
            and not self._gcs_lost
            and airborne
            and self.sim_time_s - last > self.params.gcs_loss_timeout_s
        ):
            self._gcs_lost = True
            action = self.params.gcs_loss_action
            if action != GCS_LOSS_ACTIONS["none"]:
                target_mode = {1: Mode.HOLD, 2: Mode.RTL, 3: Mode.LAND}[action]
                self.set_mode(target_mode)
                self.statustext(M.MAV_SEVERITY_WARNING, f"GCS link lost: {target_mode.value}")
        self._fence_velocity()

    def _update_landed_state(self) -> None:
        ap = self.autopilot
        on_ground = self.vehicle.state.on_ground
        if not ap.armed or (on_ground and ap.phase is not Phase.TAKEOFF):
            self._landed_state = M.MAV_LANDED_STATE_ON_GROUND
        elif ap.phase is Phase.TAKEOFF:
            self._landed_state = M.MAV_LANDED_STATE_TAKEOFF
        elif ap.phase is Phase.LAND:
            self._landed_state = M.MAV_LANDED_STATE_LANDING
        else:
            self._landed_state = M.MAV_LANDED_STATE_IN_AIR

    # --- message builders -----------------------------------------------------------------
    def time_boot_ms(self) -> int:
        return int(self.sim_time_s * 1000.0) & 0xFFFFFFFF

    def heartbeat(self) -> mavlink2.MAVLink_message:
        armed = self.autopilot.armed
        base_mode = (
            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            | M.MAV_MODE_FLAG_GUIDED_ENABLED
        )
        if armed:
            base_mode |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if self.failed:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
        autopilot = (
            M.MAV_AUTOPILOT_PX4 if self.flavour is Flavour.PX4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA
        )
        return self.mav_out.heartbeat_encode(
            M.MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode,
            custom_mode(self.flavour, self.mode),
            status,
            3,
        )

    def sys_status(self) -> mavlink2.MAVLink_message:
        health = SENSORS if not self.failed else 0
        return self.mav_out.sys_status_encode(
            SENSORS, SENSORS, health, 100, 16000, -1, 100, 0, 0, 0, 0, 0, 0
        )

    def gps_raw_int(self) -> mavlink2.MAVLink_message:
        v = self.vehicle
        s = v.state
        speed_cms = int(math.hypot(s.v_north_mps, s.v_east_mps) * 100)
        cog_cdeg = int(math.degrees(math.atan2(s.v_east_mps, s.v_north_mps)) * 100) % 36000
        return self.mav_out.gps_raw_int_encode(
            int(self.sim_time_s * 1e6),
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

    def attitude(self) -> mavlink2.MAVLink_message:
        s = self.vehicle.state
        return self.mav_out.attitude_encode(
            self.time_boot_ms(),
            s.roll_rad,
            s.pitch_rad,
            wrap_pi(s.yaw_rad),
            s.roll_rate_rps,
            s.pitch_rate_rps,
            s.yaw_rate_rps,
        )

    def global_position_int(self) -> mavlink2.MAVLink_message:
        v = self.vehicle
        s = v.state
        heading_cdeg = int(math.degrees(s.yaw_rad) * 100) % 36000
        return self.mav_out.global_position_int_encode(
            self.time_boot_ms(),
            int(v.lat_deg * 1e7),
            int(v.lon_deg * 1e7),
            int(v.alt_m * 1000),
            int(-s.down_m * 1000),
            int(s.v_north_mps * 100),
            int(s.v_east_mps * 100),
            int(s.v_down_mps * 100),
            heading_cdeg,
        )

    def local_position_ned(self) -> mavlink2.MAVLink_message:
        s = self.vehicle.state
        return self.mav_out.local_position_ned_encode(
            self.time_boot_ms(),
            s.north_m,
            s.east_m,
            s.down_m,
            s.v_north_mps,
            s.v_east_mps,
            s.v_down_mps,
        )

    def extended_sys_state(self) -> mavlink2.MAVLink_message:
        return self.mav_out.extended_sys_state_encode(
            M.MAV_VTOL_STATE_UNDEFINED, self._landed_state
        )

    def home_position(self) -> mavlink2.MAVLink_message:
        home = self.vehicle.home
        return self.mav_out.home_position_encode(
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
            int(self.sim_time_s * 1e6),
        )

    def system_time(self) -> mavlink2.MAVLink_message:
        return self.mav_out.system_time_encode(int(time.time() * 1e6), self.time_boot_ms())

    def autopilot_version(self) -> mavlink2.MAVLink_message:
        return self.mav_out.autopilot_version_encode(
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
            self.system_id,
            [0] * 18,
        )


def _param_name(param_id: str | bytes) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return param_id.split("\0", 1)[0]


def _modes_of(flavour: Flavour) -> frozenset[Mode]:
    from flight_sim.modes import mode_allowed

    return frozenset(mode for mode in Mode if mode_allowed(flavour, mode))


_BUILDERS: dict[int, Callable[[MavlinkVehicle], mavlink2.MAVLink_message]] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: MavlinkVehicle.heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: MavlinkVehicle.sys_status,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: MavlinkVehicle.gps_raw_int,
    M.MAVLINK_MSG_ID_ATTITUDE: MavlinkVehicle.attitude,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: MavlinkVehicle.global_position_int,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: MavlinkVehicle.local_position_ned,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: MavlinkVehicle.extended_sys_state,
    M.MAVLINK_MSG_ID_HOME_POSITION: MavlinkVehicle.home_position,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: MavlinkVehicle.system_time,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: MavlinkVehicle.autopilot_version,
}
