"""A small fake MAVLink vehicle for the controller-side tests (not a flight model).

It behaves like PX4 SITL or ArduPilot SITL on the wire: sends from its own UDP socket to the
controller's port (`udpout:127.0.0.1:PORT`), streams HEARTBEAT / LOCAL_POSITION_NED /
GLOBAL_POSITION_INT / EXTENDED_SYS_STATE / HOME_POSITION, ACKs commands, follows position
setpoints with a first-order "fly straight at a fixed speed" motion, and, with a signing key,
drops unsigned or wrongly signed input (counting it).
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavctl.mavlink import commands
from uavctl.mavlink.frames import LocalNedFrame
from uavctl.mavlink.profiles import profile_for, px4_custom_mode
from uavctl.mavlink.telemetry import Flavour

PX4 = "px4"
ARDUPILOT = "ardupilot"
TICK_S = 0.005
SPEED_M_S = 25.0  # fast, so tests do not wait on "flight"
OFFBOARD_MIN_SETPOINTS_PER_S = 2  # PX4: OFFBOARD only when setpoints arrive at > 2 Hz
IN_AIR_HEIGHT_M = 0.5


@dataclass
class FakeConfig:
    system_id: int = 1
    flavour: str = PX4
    heartbeat_hz: float = 10.0
    position_hz: float = 20.0
    home: tuple[float, float, float] = (47.397742, 8.545594, 488.0)  # PX4 SITL's Zurich default
    airborne_alt_m: float | None = None
    signing_key: bytes | None = None
    sign_outgoing: bool = True
    refuse: dict[int, int] = field(default_factory=dict)  # command -> MAV_RESULT to answer
    ignore_commands: set[int] = field(default_factory=set)  # never ACK these
    in_progress_first: set[int] = field(default_factory=set)  # ACK IN_PROGRESS, then ACCEPTED
    echo_targets: bool = False  # stream POSITION_TARGET_LOCAL_NED once asked for (else DENIED)


class FakeVehicle:
    def __init__(self, gcs_port: int, config: FakeConfig | None = None) -> None:
        self.cfg = config or FakeConfig()
        os.environ["MAVLINK20"] = "1"
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{gcs_port}",
            source_system=self.cfg.system_id,
            source_component=mavlink2.MAV_COMP_ID_AUTOPILOT1,
            dialect="ardupilotmega",
        )
        if self.cfg.signing_key is not None:
            # allow_unsigned_callback None: unsigned input is rejected (BAD_DATA)
            self.conn.setup_signing(self.cfg.signing_key, sign_outgoing=self.cfg.sign_outgoing)
        self.lock = threading.Lock()
        self.armed = self.cfg.airborne_alt_m is not None
        self.custom_mode = self._mode(commands.FlightMode.HOLD)
        alt = self.cfg.airborne_alt_m or 0.0
        self.pos = [0.0, 0.0, -alt]
        self.goal: list[float] | None = None
        self.setpoint_times: deque[float] = deque()
        self.setpoints: list[Any] = []
        self.commands: list[Any] = []
        self.gcs_heartbeat_times: list[float] = []
        self.rejected_signature = 0
        self.intervals_us: dict[int, float] = {}
        self.boot_s = time.monotonic()
        self.paused = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # --- helpers ----------------------------------------------------------------------------------
    def _mode(self, mode: commands.FlightMode) -> int:
        flavour = Flavour.PX4 if self.cfg.flavour == PX4 else Flavour.ARDUPILOT
        return profile_for(flavour).mode(mode).custom_mode

    def setpoint_rate_hz(self, window_s: float = 1.0) -> float:
        now = time.monotonic()
        with self.lock:
            return sum(1 for t in self.setpoint_times if t > now - window_s) / window_s

    def commands_named(self, command: int) -> list[Any]:
        with self.lock:
            return [c for c in self.commands if c.command == command]

    def pause(self) -> None:
        """Stop sending anything (simulates a lost link)."""
        self.paused = True

    def resume(self) -> None:
        self.paused = False

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()

    # --- loop ----------------------------------------------------------------------------------
    def _run(self) -> None:
        next_hb = next_pos = time.monotonic()
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0 / self.cfg.heartbeat_hz
                self._send_heartbeat()
            pos_interval_s = (
                self.intervals_us.get(
                    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / self.cfg.position_hz
                )
                * 1e-6
            )
            if now >= next_pos:
                next_pos = now + pos_interval_s
                self._send_telemetry()
            self._move(now - last)
            last = now
            try:
                readable, _, _ = select.select([self.conn.fd], [], [], TICK_S)
            except (OSError, ValueError):
                return
            if readable:
                while True:
                    try:
                        msg = self.conn.recv_msg()
                    except OSError:
                        break
                    if msg is None:
                        break
                    self._handle(msg)

    def _send(self, msg: Any) -> None:
        if not self.paused:
            self.conn.mav.send(msg)

    def _time_boot_ms(self) -> int:
        return int((time.monotonic() - self.boot_s) * 1000)

    def _send_heartbeat(self) -> None:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        autopilot = (
            mavlink2.MAV_AUTOPILOT_PX4
            if self.cfg.flavour == PX4
            else mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
        )
        self._send(
            self.conn.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_QUADROTOR,
                autopilot,
                base,
                self.custom_mode,
                mavlink2.MAV_STATE_ACTIVE,
            )
        )

    def _home_msg(self) -> Any:
        lat, lon, alt = self.cfg.home
        return self.conn.mav.home_position_encode(
            int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
        )

    def _send_telemetry(self) -> None:
        with self.lock:
            n, e, d = self.pos
        t_ms = self._time_boot_ms()
        self._send(self.conn.mav.local_position_ned_encode(t_ms, n, e, d, 0.0, 0.0, 0.0))
        lat, lon, alt = LocalNedFrame(*self.cfg.home).ned_to_geodetic(n, e, d)
        self._send(
            self.conn.mav.global_position_int_encode(
                t_ms, int(lat * 1e7), int(lon * 1e7), int(alt * 1e3), int(-d * 1e3), 0, 0, 0, 0
            )
        )
        landed = (
            mavlink2.MAV_LANDED_STATE_IN_AIR
            if -d > IN_AIR_HEIGHT_M
            else mavlink2.MAV_LANDED_STATE_ON_GROUND
        )
        self._send(self.conn.mav.extended_sys_state_encode(0, landed))
        self._send(self._home_msg())
        echo_id = mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
        goal = self.goal
        if self.cfg.echo_targets and self.intervals_us.get(echo_id, -1) > 0 and goal is not None:
            self._send(
                self.conn.mav.position_target_local_ned_encode(
                    t_ms, mavlink2.MAV_FRAME_LOCAL_NED, 0, *goal, *([0.0] * 8)
                )
            )

    def _move(self, dt_s: float) -> None:
        with self.lock:
            if not self.armed or self.goal is None:
                return
            delta = [g - p for g, p in zip(self.goal, self.pos, strict=True)]
            dist = math.sqrt(sum(v * v for v in delta))
            step = SPEED_M_S * dt_s
            if dist <= step:
                self.pos = list(self.goal)
            else:
                self.pos = [p + v * step / dist for p, v in zip(self.pos, delta, strict=True)]

    # --- input ----------------------------------------------------------------------------------
    def _handle(self, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            if "signature" in str(msg.reason).lower():
                self.rejected_signature += 1
            return
        if mtype == "HEARTBEAT" and msg.type == mavlink2.MAV_TYPE_GCS:
            with self.lock:
                self.gcs_heartbeat_times.append(time.monotonic())
        elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.target_system != self.cfg.system_id:
                return
            with self.lock:
                now = time.monotonic()
                self.setpoints.append(msg)
                self.setpoint_times.append(now)
                while self.setpoint_times and self.setpoint_times[0] < now - 2.0:
                    self.setpoint_times.popleft()
                if self._tracking():
                    self.goal = [msg.x, msg.y, msg.z]
        elif mtype == "COMMAND_LONG":
            if msg.target_system != self.cfg.system_id:
                return
            with self.lock:
                self.commands.append(msg)
            self._command(msg)

    def _tracking(self) -> bool:
        return self.custom_mode == self._mode(commands.FlightMode.POSITION)

    def _ack(self, command: int, result: int) -> None:
        self._send(self.conn.mav.command_ack_encode(command, result, 0, 0, 255, 190))

    def _command(self, msg: Any) -> None:
        cmd = msg.command
        if cmd in self.cfg.ignore_commands:
            return
        if cmd in self.cfg.refuse:
            self._ack(cmd, self.cfg.refuse[cmd])
            return
        if cmd in self.cfg.in_progress_first:
            self._ack(cmd, mavlink2.MAV_RESULT_IN_PROGRESS)
        result = mavlink2.MAV_RESULT_ACCEPTED
        if cmd == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 == commands.ARM
        elif cmd == mavlink2.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(msg)
        elif cmd == mavlink2.MAV_CMD_NAV_TAKEOFF:
            if self.cfg.flavour == ARDUPILOT and self.armed and self._tracking():
                with self.lock:
                    self.goal = [self.pos[0], self.pos[1], -msg.param7]
            else:
                result = mavlink2.MAV_RESULT_DENIED
        elif cmd == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            echo_id = mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
            if int(msg.param1) == echo_id and not self.cfg.echo_targets:
                result = mavlink2.MAV_RESULT_DENIED
            else:
                self.intervals_us[int(msg.param1)] = msg.param2
        elif cmd == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            if int(msg.param1) == mavlink2.MAVLINK_MSG_ID_HOME_POSITION:
                self._send(self._home_msg())
        else:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
        self._ack(cmd, result)

    def _set_mode(self, msg: Any) -> int:
        if self.cfg.flavour == PX4:
            wanted = px4_custom_mode(int(msg.param2), int(msg.param3))
            streaming = self.setpoint_rate_hz() > OFFBOARD_MIN_SETPOINTS_PER_S
            if wanted == self._mode(commands.FlightMode.POSITION) and not streaming:
                return mavlink2.MAV_RESULT_DENIED
        else:
            wanted = int(msg.param2)
        self.custom_mode = wanted
        with self.lock:
            self.goal = None if not self._tracking() else self.goal
        return mavlink2.MAV_RESULT_ACCEPTED
