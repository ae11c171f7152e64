"""The vehicle side of MAVLink: one UDP endpoint per simulated vehicle (pymavlink, MAVLink 2).

A ``MavlinkVehicle`` owns a ``Vehicle`` (physics) and an ``Autopilot`` and wires the rooms that map
MAVLink onto them, one job each:

- ``link``: UDP socket, framing, signing, peers (``flight_sim/link.py``)
- ``commands``: COMMAND_LONG / COMMAND_INT with COMMAND_ACK (``flight_sim/commands.py``)
- ``setpoints`` and ``fence``: position targets and the geofence (``setpoints.py``, ``fence.py``)
- ``param_table``: the parameter protocol (``params.py``)
- ``streams``: telemetry schedule and message builders (``streams.py``, ``telemetry.py``)
- ``failsafes``: link-loss and fence actions, autopilot events (``failsafes.py``)
- ``missions`` and ``navigator``: the mission protocol and flying plans (``mission_protocol.py``,
  ``navigator.py``)
- ``profile``: everything PX4 and ArduPilot do differently (``flight_sim/flavours/``)

This module keeps what ties them together: message dispatch, mode switching and the tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from flight_sim.autopilot import Autopilot, Phase
from flight_sim.commands import CommandHandler
from flight_sim.failsafes import FAILSAFE_CHECK_S, Failsafes
from flight_sim.fence import Fence, FenceGuard
from flight_sim.flavours import Flavour, profile_for
from flight_sim.link import COMPONENT_ID, Counters, Link, load_signing_key
from flight_sim.mission_protocol import MissionStore
from flight_sim.modes import HOLD_LIKE, Mode
from flight_sim.navigator import Navigator
from flight_sim.params import GCS_LOSS_ACTIONS, Params, ParamTable
from flight_sim.setpoints import Setpoints
from flight_sim.streams import DEFAULT_INTERVALS_S, Streams
from flight_sim.vehicle import CONTROL_DT_S, Vehicle, VehicleFaultError

M = mavutil.mavlink
STATUSTEXT_MIN_INTERVAL_S = 1.0

__all__ = [
    "COMPONENT_ID",
    "DEFAULT_INTERVALS_S",
    "GCS_LOSS_ACTIONS",
    "Counters",
    "EndpointConfig",
    "Fence",
    "MavlinkVehicle",
    "Params",
    "load_signing_key",
]


@dataclass
class EndpointConfig:
    system_id: int
    bind_host: str = "127.0.0.1"
    bind_port: int = 0
    targets: list[tuple[str, int]] = field(default_factory=list)
    flavour: Flavour = Flavour.PX4
    signing_key: bytes | None = None
    fence: Fence | None = None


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
        self.profile = profile_for(config.flavour)
        self.system_id = config.system_id
        self.autopilot = autopilot if autopilot is not None else Autopilot()
        self.params = params if params is not None else Params()
        self.autopilot.rtl_altitude_m = self.params.rtl_alt_m
        self.counters = Counters()
        self.link = Link(
            config.system_id,
            config.bind_host,
            config.bind_port,
            config.targets,
            config.signing_key,
            self.counters,
        )
        self.sock = self.link.sock
        self.address = self.link.address
        self.mav_out = self.link.mav_out
        self.send = self.link.send

        self.mode = Mode.HOLD
        self.failed = False
        self.sim_time_s = 0.0
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self._next_failsafe_check_s = 0.0
        self._last_statustext_s: dict[str, float] = {}
        self.fence = FenceGuard(self, config.fence)
        self.setpoints = Setpoints(self)
        self.streams = Streams(self)
        self.param_table = ParamTable(self)
        self.failsafes = Failsafes(self)
        self.navigator = Navigator(self)
        self.missions = MissionStore(self, self.navigator.validate, self.navigator.on_stored)
        self.commands = CommandHandler(self)
        self._dispatch_table = self._build_dispatch()
        # Bound once: poll_input runs every other tick for every vehicle.
        self._poll = self.link.poll
        self._on_message = self._dispatch
        self._on_error = self._input_error
        if vehicle.airborne_start:
            self.autopilot.update(CONTROL_DT_S, vehicle.state)
            self.autopilot.start_airborne()

    # --- sockets --------------------------------------------------------------------------
    def fileno(self) -> int:
        return self.link.fileno()

    def close(self) -> None:
        self.link.close()

    def poll_input(self) -> None:
        """Read and handle every datagram waiting on the socket."""
        self._poll(self._on_message, self._on_error)

    def handle_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        """Parse one datagram and act on every valid message in it; never raises."""
        self.link.handle_datagram(data, addr, self._dispatch, self._input_error)

    def _input_error(self, exc: Exception) -> None:
        self.statustext(
            M.MAV_SEVERITY_WARNING, f"input error: {type(exc).__name__}", key="input-error"
        )

    def statustext(self, severity: int, text: str, key: str | None = None) -> None:
        """Send a STATUSTEXT; with ``key``, at most one per STATUSTEXT_MIN_INTERVAL_S sim s."""
        if key is not None:
            last = self._last_statustext_s.get(key, -math.inf)
            if self.sim_time_s - last < STATUSTEXT_MIN_INTERVAL_S:
                return
            self._last_statustext_s[key] = self.sim_time_s
        self.send(self.mav_out.statustext_encode(severity, text[:50].encode("ascii", "replace")))

    # --- dispatch -------------------------------------------------------------------------
    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        ok = target_system in (0, self.system_id) and (
            target_component is None or target_component in (0, COMPONENT_ID)
        )
        if not ok:
            self.counters.wrong_target += 1
        return ok

    def _build_dispatch(
        self,
    ) -> dict[int, tuple[Callable[[mavlink2.MAVLink_message], None], bool, bool]]:
        """message id -> (handler, addressed to a system, addressed to a component)."""
        sp, cmd, par, mis = self.setpoints, self.commands, self.param_table, self.missions
        return {
            M.MAVLINK_MSG_ID_HEARTBEAT: (self.failsafes.handle_heartbeat, False, False),
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: (sp.handle_local, True, False),
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: (sp.handle_global, True, False),
            M.MAVLINK_MSG_ID_COMMAND_LONG: (cmd.handle_long, True, True),
            M.MAVLINK_MSG_ID_COMMAND_INT: (cmd.handle_int, True, True),
            M.MAVLINK_MSG_ID_SET_MODE: (self._handle_set_mode, True, False),
            M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: (self._handle_data_stream, True, True),
            M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: (par.handle_request_list, True, True),
            M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: (par.handle_read, True, True),
            M.MAVLINK_MSG_ID_PARAM_SET: (par.handle_set, True, True),
            M.MAVLINK_MSG_ID_MISSION_COUNT: (mis.handle_count, True, True),
            M.MAVLINK_MSG_ID_MISSION_ITEM_INT: (mis.handle_item, True, True),
            M.MAVLINK_MSG_ID_MISSION_ITEM: (mis.handle_item, True, True),
            M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: (mis.handle_request_list, True, True),
            M.MAVLINK_MSG_ID_MISSION_REQUEST_INT: (mis.handle_request, True, True),
            M.MAVLINK_MSG_ID_MISSION_REQUEST: (mis.handle_request, True, True),
            M.MAVLINK_MSG_ID_MISSION_ACK: (mis.handle_ack, True, True),
            M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: (mis.handle_clear_all, True, True),
            M.MAVLINK_MSG_ID_MISSION_SET_CURRENT: (mis.handle_set_current, True, True),
        }

    def _dispatch(self, msg: mavlink2.MAVLink_message) -> None:
        entry = self._dispatch_table.get(msg.get_msgId())
        if entry is None:
            return
        handler, to_system, to_component = entry
        if to_system and not self._for_us(
            msg.target_system, msg.target_component if to_component else None
        ):
            return
        handler(msg)

    def _handle_set_mode(self, msg: mavlink2.MAVLink_message) -> None:
        mode = self.profile.mode_from_custom(msg.custom_mode)
        ok = mode is not None and self.set_mode(mode)
        result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED
        self.commands.ack(msg, M.MAVLINK_MSG_ID_SET_MODE, result)

    def _handle_data_stream(self, msg: mavlink2.MAVLink_message) -> None:
        self.streams.handle_data_stream(msg.req_stream_id, msg.req_message_rate, msg.start_stop)

    # --- modes ----------------------------------------------------------------------------
    @property
    def _last_gcs_heartbeat_s(self) -> float | None:
        return self.failsafes.last_gcs_heartbeat_s

    def setpoints_streaming(self) -> bool:
        return self.setpoints.streaming()

    def set_mode(self, mode: Mode) -> bool:
        """Switch mode and start what it means. False if the vehicle refuses it."""
        ap = self.autopilot
        if mode not in self.profile.custom_modes:
            return False
        airborne = ap.armed and not self.vehicle.state.on_ground
        setpoint = self.setpoints.target
        if mode is Mode.MISSION and not self.navigator.can_start_mission():
            self.statustext(M.MAV_SEVERITY_WARNING, "mission refused: no mission")
            return False
        if mode is Mode.OFFBOARD and (not self.setpoints.streaming() or setpoint is None):
            self.statustext(M.MAV_SEVERITY_WARNING, "offboard refused: no setpoints")
            return False
        if mode is not self.mode or mode is Mode.ORBIT:
            self.navigator.stop()
        if mode is Mode.OFFBOARD:
            if ap.armed and setpoint is not None:
                ap.track(setpoint)
        elif mode is Mode.GUIDED:
            if airborne:
                ap.hold()
                if setpoint is not None and self.setpoints.streaming():
                    ap.track(setpoint)
        elif mode in HOLD_LIKE:
            if ap.armed:
                ap.hold()
        elif mode is Mode.TAKEOFF:
            if ap.armed and self.vehicle.state.on_ground:
                ap.takeoff(self.fence.takeoff_height_m(self.params.takeoff_alt_m))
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
        elif mode is Mode.MISSION and self.navigator.finished:
            self.navigator.set_current(self.navigator.current_seq)  # fly the last item again
        self.mode = mode
        return True

    def on_armed(self) -> None:
        ap = self.autopilot
        setpoint = self.setpoints.target
        if self.mode is Mode.OFFBOARD and setpoint is not None:
            ap.track(setpoint)
        elif self.mode is Mode.TAKEOFF:
            ap.takeoff(self.fence.takeoff_height_m(self.params.takeoff_alt_m))

    def update_landed_state(self) -> None:
        ap = self.autopilot
        on_ground = self.vehicle.state.on_ground
        if not ap.armed or (on_ground and ap.phase is not Phase.TAKEOFF):
            self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        elif ap.phase is Phase.TAKEOFF:
            self.landed_state = M.MAV_LANDED_STATE_TAKEOFF
        elif ap.phase is Phase.LAND:
            self.landed_state = M.MAV_LANDED_STATE_LANDING
        else:
            self.landed_state = M.MAV_LANDED_STATE_IN_AIR

    def send_message(self, msg_id: int) -> bool:
        """Send one message now (REQUEST_MESSAGE and the streams). False if not available."""
        return self.streams.send_message(msg_id)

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
            self.failsafes.check()
            if self.navigator.active:
                self.navigator.update()
            if self.missions.uploading:
                self.missions.poll_timeouts()
        streams = self.streams
        if now >= streams.next_any_due_s:
            streams.send_due(now)
