"""Controller-side MAVLink links: one `VehicleLink` per vehicle, grouped in a `FleetLink`.

An `_Endpoint` owns one pymavlink connection (one URL) and one daemon thread that receives,
routes each message to the `VehicleLink` of its source system id, and sends this GCS's HEARTBEAT
at 1 Hz. Several vehicles may share one URL (routed by `msg.get_srcSystem()`), or each vehicle may
have its own. Every send goes through one lock per endpoint, because pymavlink's packer (sequence
number, signing timestamp) is not thread-safe.
"""

from __future__ import annotations

import math
import os
import select
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavctl.mavlink.frames import HomePosition
from uavctl.mavlink.signing import SigningConfig
from uavctl.mavlink.telemetry import Flavour, VehicleState
from uavctl.mavlink.tlog import TlogWriter
from uavctl.mavlink.wire import mavlink2_connection

DEFAULT_DIALECT = "ardupilotmega"  # superset of common: PX4 and ArduPilot messages both decode
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink2.MAV_COMP_ID_MISSIONPLANNER  # 190
AUTOPILOT_COMPONENT_ID = mavlink2.MAV_COMP_ID_AUTOPILOT1  # 1
GCS_HEARTBEAT_PERIOD_S = 1.0
RX_POLL_S = 0.05  # select() timeout; bounds how long close() waits for the thread
MAX_DATAGRAMS_PER_WAKE = 256  # keep the heartbeat tick timely under a flood
UDP_MAX_DATAGRAM_BYTES = 65535
UDP_PEER_TIMEOUT_S = 10.0  # forget a UDP peer address not heard from for this long
ALIVE_HEARTBEAT_AGE_S = 3.0  # wait_heartbeat(): a heartbeat this recent counts as "alive now"
LINK_GAP_S = 3.0  # a heartbeat after a longer silence counts as a recovery (re-request streams)
REBOOT_BACKSTEP_MS = 1000  # time_boot_ms going back by more than this means the vehicle restarted
DEFAULT_ACK_TIMEOUT_S = 1.0
DEFAULT_COMMAND_ATTEMPTS = 3
COMMAND_LONG_PARAM_COUNT = 7
US_PER_S = 1_000_000
UINT16_UNKNOWN = 65535  # GLOBAL_POSITION_INT.hdg when unknown
# MAVLink 2 signing timestamps are in 10 µs units since 2015-01-01 00:00:00 UTC.
SIGNING_EPOCH_UNIX_S = 1420070400
SIGNING_TICKS_PER_S = 100_000
NON_VEHICLE_TYPES = frozenset(
    {
        mavlink2.MAV_TYPE_GCS,
        mavlink2.MAV_TYPE_GIMBAL,
        mavlink2.MAV_TYPE_ADSB,
        mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink2.MAV_TYPE_CAMERA,
    }
)
MAV_RESULT_NAMES: dict[int, str] = {k: v.name for k, v in mavlink2.enums["MAV_RESULT"].items()}
MAV_CMD_NAMES: dict[int, str] = {k: v.name for k, v in mavlink2.enums["MAV_CMD"].items()}


class LinkError(RuntimeError):
    """A MAVLink link could not be opened or a vehicle misbehaved."""


class HeartbeatTimeoutError(LinkError, TimeoutError):
    """A vehicle did not send a HEARTBEAT in time; the message names it (URL + system id)."""


class CommandError(LinkError):
    """A COMMAND_LONG was refused or never acknowledged."""

    def __init__(self, message: str, command: int, result: int | None) -> None:
        super().__init__(message)
        self.command = command
        self.result = result

    @property
    def result_name(self) -> str | None:
        return None if self.result is None else MAV_RESULT_NAMES.get(self.result, str(self.result))


class CommandRefusedError(CommandError):
    """COMMAND_ACK with a result other than ACCEPTED (the message holds the MAV_RESULT name)."""


class CommandTimeoutError(CommandError, TimeoutError):
    """No COMMAND_ACK after every retry."""


def command_name(command: int) -> str:
    return MAV_CMD_NAMES.get(command, f"MAV_CMD {command}")


def message_id(message: int | str) -> int:
    """MAVLink message id from an id or a name such as "LOCAL_POSITION_NED"."""
    if isinstance(message, int):
        return message
    msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{message.upper()}", None)
    if msg_id is None:
        raise ValueError(f"unknown MAVLink message name {message!r}")
    return int(msg_id)


def flavour_of_autopilot(autopilot: int) -> Flavour | None:
    if autopilot == mavlink2.MAV_AUTOPILOT_PX4:
        return Flavour.PX4
    if autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return Flavour.ARDUPILOT
    return None


def is_vehicle_heartbeat(msg: Any) -> bool:
    """True for a HEARTBEAT from an autopilot (not a GCS, gimbal, camera or companion)."""
    return msg.type not in NON_VEHICLE_TYPES and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID


@dataclass(frozen=True)
class VehicleSpec:
    """Where to find one vehicle: a pymavlink URL and optionally its system id.

    Text form (for `--vehicle`): `URL` or `URL#SYSID`, e.g. `udpin:0.0.0.0:14540` or
    `udpin:0.0.0.0:14550#2`. Without a system id the link adopts the first vehicle that sends a
    HEARTBEAT on that URL and is not claimed by another spec.
    """

    url: str
    system_id: int | None = None

    @classmethod
    def parse(cls, text: str) -> VehicleSpec:
        url, sep, sysid_text = text.rpartition("#")
        if not sep:
            return cls(text)
        try:
            system_id = int(sysid_text)
        except ValueError:
            raise ValueError(
                f"vehicle spec {text!r}: system id {sysid_text!r} is not an integer"
            ) from None
        if not 1 <= system_id <= 255:
            raise ValueError(f"vehicle spec {text!r}: system id must be 1..255, got {system_id}")
        return cls(url, system_id)

    def __str__(self) -> str:
        return self.url if self.system_id is None else f"{self.url}#{self.system_id}"


class _Endpoint:
    """One pymavlink connection, its receive/heartbeat thread and its routing table."""

    def __init__(
        self,
        url: str,
        *,
        dialect: str,
        source_system: int,
        source_component: int,
        signing: SigningConfig | None,
        signing_link_id: int,
        tlog: TlogWriter | None,
    ) -> None:
        self.url = url
        self.source_system = source_system
        try:
            # always MAVLink 2 (signing, extensions), like PX4/ArduPilot SITL; per connection,
            # not through the process-wide MAVLINK20 variable (`uavctl.mavlink.wire`)
            self._conn = mavlink2_connection(
                url, source_system=source_system, source_component=source_component, dialect=dialect
            )
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open MAVLink URL {url!r}: {exc}") from exc
        self.mav = self._conn.mav
        self.mav.robust_parsing = True  # malformed input becomes BAD_DATA, never an exception
        # A UDP server socket (udpin:) may hear many vehicles; we read it ourselves to learn each
        # sender's address and answer each vehicle on its own address.
        self._udp_socket: socket.socket | None = (
            self._conn.port
            if isinstance(self._conn, mavutil.mavudp) and self._conn.udp_server
            else None
        )
        self._lock = threading.Lock()  # guards self.mav (packer/parser state) and peer tables
        self._peers: dict[tuple[str, int], float] = {}
        self._addr_by_sysid: dict[int, tuple[str, int]] = {}
        self._links: list[VehicleLink] = []
        self._by_sysid: dict[int, VehicleLink] = {}
        self.heard_system_ids: set[int] = set()
        self.tlog = tlog
        self.signing = signing
        self.default_link_id = signing_link_id
        self._badsig_seen = 0
        if signing is not None:
            self._conn.setup_signing(
                signing.key,
                sign_outgoing=True,
                allow_unsigned_callback=self._allow_unsigned,
                link_id=signing_link_id,
            )
        self.bad_data_count = 0
        self.bad_signature_count = 0
        self.send_error_count = 0
        self.gcs_heartbeats_sent = 0
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"mavlink {url}", daemon=True)

    # --- setup ---------------------------------------------------------------------------------
    def attach(self, link: VehicleLink) -> None:
        with self._lock:
            if link.system_id is not None:
                if link.system_id in self._by_sysid:
                    raise ValueError(f"system id {link.system_id} listed twice for {self.url}")
                self._by_sysid[link.system_id] = link
            self._links.append(link)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._closed.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)
        with self._lock:
            self._conn.close()

    # --- signing ---------------------------------------------------------------------------------
    def _allow_unsigned(self, mav: Any, _msg_id: int) -> bool:
        # pymavlink asks this both for unsigned messages and for signed ones whose signature
        # failed; it counts the latter in badsig_count just before asking, which tells them apart.
        bad = mav.signing.badsig_count
        if bad != self._badsig_seen:
            self._badsig_seen = bad
            return False
        return self.signing is not None and self.signing.accept_unsigned_incoming

    # --- sending -------------------------------------------------------------------------------
    def send(self, msg: Any, *, system_id: int | None = None, link_id: int | None = None) -> None:
        """Pack and send; to `system_id`'s address when known (UDP server), else to all peers."""
        with self._lock:
            if self.signing is not None:
                self.mav.signing.link_id = self.default_link_id if link_id is None else link_id
                # Keep the signing clock at wall time: pymavlink only adds 1 per packet, so a
                # long, quiet run falls > 1 min behind and a restarted vehicle would reject us.
                wall_ticks = int((time.time() - SIGNING_EPOCH_UNIX_S) * SIGNING_TICKS_PER_S)
                self.mav.signing.timestamp = max(self.mav.signing.timestamp, wall_ticks)
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            self.mav.total_packets_sent += 1
            self.mav.total_bytes_sent += len(buf)
            self._transmit(buf, system_id)
        if self.tlog is not None:
            self.tlog.write(buf)

    def _transmit(self, buf: bytes, system_id: int | None) -> None:
        if self._udp_socket is None:
            self._conn.write(buf)
            return
        addr = self._addr_by_sysid.get(system_id) if system_id is not None else None
        targets = [addr] if addr is not None else list(self._peers)
        for target in targets:
            try:
                self._udp_socket.sendto(buf, target)
            except OSError:
                self.send_error_count += 1

    def _send_gcs_heartbeat(self) -> None:
        msg = self.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE
        )
        self.send(msg)
        self.gcs_heartbeats_sent += 1

    # --- receiving -------------------------------------------------------------------------------
    def _run(self) -> None:
        next_heartbeat_s = time.monotonic()
        while not self._closed.is_set():
            now = time.monotonic()
            if now >= next_heartbeat_s:
                self._send_gcs_heartbeat()
                next_heartbeat_s += GCS_HEARTBEAT_PERIOD_S
                if next_heartbeat_s < now:  # we were stalled; do not burst to catch up
                    next_heartbeat_s = now + GCS_HEARTBEAT_PERIOD_S
                for link in list(self._links):
                    link._tick()
                self._prune_peers(now)
            timeout_s = max(0.0, min(RX_POLL_S, next_heartbeat_s - now))
            try:
                readable, _, _ = select.select([self._conn.fd], [], [], timeout_s)
            except (OSError, ValueError):
                if self._closed.is_set():
                    break
                time.sleep(RX_POLL_S)
                continue
            if readable:
                try:
                    self._drain()
                except OSError:
                    if self._closed.is_set():
                        break

    def _drain(self) -> None:
        for _ in range(MAX_DATAGRAMS_PER_WAKE):
            if self._udp_socket is not None:
                try:
                    data, addr = self._udp_socket.recvfrom(UDP_MAX_DATAGRAM_BYTES)
                except (BlockingIOError, InterruptedError):
                    return
                now = time.monotonic()
                with self._lock:
                    self._peers[addr] = now
                    msgs = self.mav.parse_buffer(data) or []
                for msg in msgs:
                    self._handle(msg, addr, now)
            else:
                with self._lock:
                    msg = self._conn.recv_msg()
                if msg is None:
                    return
                self._handle(msg, None, time.monotonic())

    def _prune_peers(self, now: float) -> None:
        with self._lock:
            for addr, seen in list(self._peers.items()):
                if now - seen > UDP_PEER_TIMEOUT_S:
                    del self._peers[addr]

    def _handle(self, msg: Any, addr: tuple[str, int] | None, now: float) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.bad_data_count += 1
            if "signature" in str(getattr(msg, "reason", "")).lower():
                self.bad_signature_count += 1
            return
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf())
        src = msg.get_srcSystem()
        if src == self.source_system:
            return  # another GCS with our id, or our own echo
        self.heard_system_ids.add(src)
        link = self._by_sysid.get(src)
        if link is None and mtype == "HEARTBEAT" and is_vehicle_heartbeat(msg):
            link = self._claim(src)
        if link is None:
            return
        if addr is not None:
            self._addr_by_sysid[src] = addr  # latest address: follows a restarted vehicle
        link._handle(msg, now)

    def _claim(self, system_id: int) -> VehicleLink | None:
        with self._lock:
            for link in self._links:
                if link.system_id is None:
                    link._adopt_system_id(system_id)
                    self._by_sysid[system_id] = link
                    return link
        return None


class VehicleLink:
    """The controller's view of one vehicle: latest telemetry, commands with ACKs, sending.

    Create with `VehicleLink.open(url, system_id=...)` for a single vehicle, or get them from a
    `FleetLink`. Thread-safe: telemetry is updated by the endpoint's thread; `state()` returns an
    immutable snapshot.
    """

    def __init__(
        self, endpoint: _Endpoint, system_id: int | None, link_id: int, *, owns_endpoint: bool
    ) -> None:
        self._endpoint = endpoint
        self._system_id = system_id
        self.link_id = link_id
        self._owns_endpoint = owns_endpoint
        self._cond = threading.Condition()
        self._state = VehicleState(system_id=system_id or 0)
        self._latest: dict[str, Any] = {}
        self._msg_counts: dict[str, int] = {}
        self._acks: dict[int, tuple[int, Any]] = {}  # command -> (ack counter, last COMMAND_ACK)
        self._command_lock = threading.Lock()
        self._intervals_us: dict[int, float] = {}  # re-sent after a link gap or reboot
        self._rerequest_streams = False
        self.recovery_count = 0
        self._created_s = time.monotonic()

    @classmethod
    def open(
        cls,
        url: str,
        *,
        system_id: int | None = None,
        signing: SigningConfig | None = None,
        tlog: TlogWriter | None = None,
        dialect: str = DEFAULT_DIALECT,
        link_id: int = 1,
    ) -> VehicleLink:
        endpoint = _Endpoint(
            url,
            dialect=dialect,
            source_system=GCS_SYSTEM_ID,
            source_component=GCS_COMPONENT_ID,
            signing=signing,
            signing_link_id=link_id,
            tlog=tlog,
        )
        link = cls(endpoint, system_id, link_id, owns_endpoint=True)
        endpoint.attach(link)
        endpoint.start()
        return link

    # --- identity ---------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        return self._endpoint.url

    @property
    def system_id(self) -> int | None:
        return self._system_id

    @property
    def name(self) -> str:
        """`URL#SYSID` (or `URL#?` before the first heartbeat), for messages and logs."""
        return f"{self.url}#{self._system_id if self._system_id is not None else '?'}"

    def _adopt_system_id(self, system_id: int) -> None:
        with self._cond:
            self._system_id = system_id
            self._state = replace(self._state, system_id=system_id)

    # --- telemetry -------------------------------------------------------------------------------
    def state(self) -> VehicleState:
        with self._cond:
            return self._state

    def latest_message(self, msg_type: str) -> Any | None:
        """The last received message of a type (e.g. "SYS_STATUS"), or None."""
        with self._cond:
            return self._latest.get(msg_type)

    def message_count(self, msg_type: str) -> int:
        with self._cond:
            return self._msg_counts.get(msg_type, 0)

    def wait_for(
        self, predicate: Callable[[VehicleState], bool], timeout_s: float, what: str
    ) -> VehicleState:
        """Block until `predicate(state())` holds; else TimeoutError naming vehicle and `what`."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate(self._state):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"vehicle {self.name}: no {what} within {timeout_s:.1f} s")
                self._cond.wait(remaining)
            return self._state

    def wait_message(self, msg_type: str, timeout_s: float) -> Any:
        """Block until a new message of `msg_type` arrives (after this call); return it."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            start = self._msg_counts.get(msg_type, 0)
            while self._msg_counts.get(msg_type, 0) == start:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(
                        f"vehicle {self.name}: no {msg_type} within {timeout_s:.1f} s"
                    )
                self._cond.wait(remaining)
            return self._latest[msg_type]

    def wait_heartbeat(self, timeout_s: float) -> VehicleState:
        """Block until the vehicle is alive (a HEARTBEAT in the last few seconds).

        Raises `HeartbeatTimeoutError` naming the URL and system id, and what else was heard there.
        """

        def alive(state: VehicleState) -> bool:
            last = state.last_heartbeat_monotonic_s
            return last is not None and time.monotonic() - last <= ALIVE_HEARTBEAT_AGE_S

        try:
            return self.wait_for(alive, timeout_s, "HEARTBEAT")
        except TimeoutError:
            heard = sorted(self._endpoint.heard_system_ids)
            detail = f"heard system ids {heard} there" if heard else "nothing received on that URL"
            if self._endpoint.bad_signature_count:
                detail += (
                    f"; {self._endpoint.bad_signature_count} messages failed the signature check"
                )
            sysid = self._system_id if self._system_id is not None else "any"
            raise HeartbeatTimeoutError(
                f"no HEARTBEAT from vehicle at {self.url} (system id {sysid}) "
                f"within {timeout_s:.1f} s ({detail})"
            ) from None

    def is_lost(self, timeout_s: float) -> bool:
        """True if no HEARTBEAT arrived in the last `timeout_s` (or ever). Clears by itself when
        heartbeats return."""
        last = self.state().last_heartbeat_monotonic_s
        return last is None or time.monotonic() - last > timeout_s

    def heartbeat_age_s(self) -> float:
        last = self.state().last_heartbeat_monotonic_s
        return math.inf if last is None else time.monotonic() - last

    def _handle(self, msg: Any, now: float) -> None:
        mtype = msg.get_type()
        with self._cond:
            self._latest[mtype] = msg
            self._msg_counts[mtype] = self._msg_counts.get(mtype, 0) + 1
            s = self._state
            if mtype == "HEARTBEAT":
                if is_vehicle_heartbeat(msg):
                    last = s.last_heartbeat_monotonic_s
                    if last is not None and now - last > LINK_GAP_S:
                        self.recovery_count += 1
                        self._rerequest_streams = True
                    s = replace(
                        s,
                        armed=bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED),
                        base_mode=msg.base_mode,
                        custom_mode=msg.custom_mode,
                        system_status=msg.system_status,
                        mav_type=msg.type,
                        autopilot=msg.autopilot,
                        flavour=flavour_of_autopilot(msg.autopilot),
                        last_heartbeat_monotonic_s=now,
                        heartbeat_count=s.heartbeat_count + 1,
                    )
            elif mtype == "LOCAL_POSITION_NED":
                s = self._with_boot_time(s, msg.time_boot_ms)
                s = replace(
                    s,
                    north_m=msg.x,
                    east_m=msg.y,
                    down_m=msg.z,
                    vn_m_s=msg.vx,
                    ve_m_s=msg.vy,
                    vd_m_s=msg.vz,
                    local_position_monotonic_s=now,
                )
            elif mtype == "GLOBAL_POSITION_INT":
                s = self._with_boot_time(s, msg.time_boot_ms)
                s = replace(
                    s,
                    lat_deg=msg.lat * 1e-7,
                    lon_deg=msg.lon * 1e-7,
                    alt_msl_m=msg.alt * 1e-3,
                    relative_alt_m=msg.relative_alt * 1e-3,
                    heading_deg=math.nan if msg.hdg == UINT16_UNKNOWN else msg.hdg * 1e-2,
                )
            elif mtype == "ATTITUDE":
                s = replace(
                    s,
                    roll_deg=math.degrees(msg.roll),
                    pitch_deg=math.degrees(msg.pitch),
                    yaw_deg=math.degrees(msg.yaw),
                )
            elif mtype == "EXTENDED_SYS_STATE":
                s = replace(s, landed_state=msg.landed_state)
            elif mtype == "HOME_POSITION":
                s = replace(
                    s,
                    home=HomePosition(
                        lat_deg=msg.latitude * 1e-7,
                        lon_deg=msg.longitude * 1e-7,
                        alt_msl_m=msg.altitude * 1e-3,
                        x_m=msg.x,
                        y_m=msg.y,
                        z_m=msg.z,
                    ),
                )
            elif mtype == "COMMAND_ACK":
                counter = self._acks.get(msg.command, (0, None))[0] + 1
                self._acks[msg.command] = (counter, msg)
            self._state = s
            self._cond.notify_all()

    def _with_boot_time(self, s: VehicleState, time_boot_ms: int) -> VehicleState:
        if s.time_boot_ms is not None and time_boot_ms + REBOOT_BACKSTEP_MS < s.time_boot_ms:
            self._rerequest_streams = True
            return replace(s, time_boot_ms=time_boot_ms, reboot_count=s.reboot_count + 1, home=None)
        return replace(s, time_boot_ms=time_boot_ms)

    def _tick(self) -> None:
        """Called at 1 Hz by the endpoint thread: after a gap or reboot, re-request streams."""
        with self._cond:
            if not self._rerequest_streams or self._system_id is None:
                return
            self._rerequest_streams = False
            intervals = dict(self._intervals_us)
        for msg_id, interval_us in intervals.items():
            self._send_command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us), 0)
        self._send_command_long(
            mavlink2.MAV_CMD_REQUEST_MESSAGE, (mavlink2.MAVLINK_MSG_ID_HOME_POSITION,), 0
        )

    # --- sending ---------------------------------------------------------------------------------
    @property
    def mav(self) -> Any:
        """pymavlink MAVLink object, for its `*_encode` constructors (never send with it)."""
        return self._endpoint.mav

    def send(self, msg: Any) -> None:
        """Send a message to this vehicle (signed with this link's id when signing is on)."""
        self._endpoint.send(msg, system_id=self._system_id, link_id=self.link_id)

    def boot_time_ms(self) -> int:
        """Milliseconds since this link was created (for outgoing time_boot_ms fields)."""
        return int((time.monotonic() - self._created_s) * 1000) & 0xFFFFFFFF

    def _require_system_id(self) -> int:
        if self._system_id is None:
            raise LinkError(f"vehicle at {self.url}: system id unknown (wait_heartbeat() first)")
        return self._system_id

    def _send_command_long(self, command: int, params: Sequence[float], confirmation: int) -> None:
        p = [float(v) for v in params] + [0.0] * (COMMAND_LONG_PARAM_COUNT - len(params))
        msg = self.mav.command_long_encode(
            self._require_system_id(), AUTOPILOT_COMPONENT_ID, command, confirmation, *p
        )
        self.send(msg)

    def command_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout_s: float = DEFAULT_ACK_TIMEOUT_S,
        attempts: int = DEFAULT_COMMAND_ATTEMPTS,
    ) -> Any:
        """Send COMMAND_LONG and wait for its COMMAND_ACK, re-sending up to `attempts` times.

        Returns the ACK when ACCEPTED. MAV_RESULT_IN_PROGRESS extends the wait. Raises
        `CommandRefusedError` (any other result; the message holds its MAV_RESULT name) or
        `CommandTimeoutError` (no ACK after every attempt).
        """
        if len(params) > COMMAND_LONG_PARAM_COUNT:
            raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
        self._require_system_id()
        with self._command_lock:
            for attempt in range(attempts):
                with self._cond:
                    seen = self._acks.get(command, (0, None))[0]
                # confirmation counts re-sends, so the vehicle can tell a retry from a new command
                self._send_command_long(command, params, confirmation=attempt)
                ack = self._wait_ack(command, seen, timeout_s)
                if ack is None:
                    continue
                if ack.result == mavlink2.MAV_RESULT_ACCEPTED:
                    return ack
                name = MAV_RESULT_NAMES.get(ack.result, str(ack.result))
                raise CommandRefusedError(
                    f"{command_name(command)} refused by vehicle {self.name}: {name}",
                    command,
                    ack.result,
                )
            raise CommandTimeoutError(
                f"{command_name(command)}: no COMMAND_ACK from vehicle {self.name} "
                f"after {attempts} attempts of {timeout_s:.1f} s",
                command,
                None,
            )

    def _wait_ack(self, command: int, seen: int, timeout_s: float) -> Any | None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                counter, ack = self._acks.get(command, (0, None))
                if counter > seen:
                    if ack.result != mavlink2.MAV_RESULT_IN_PROGRESS:
                        return ack
                    seen = counter  # still working on it: wait for the final ACK
                    deadline = time.monotonic() + timeout_s
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)

    def request_message_interval(
        self, message: int | str, rate_hz: float, *, timeout_s: float = DEFAULT_ACK_TIMEOUT_S
    ) -> None:
        """Ask for a message at `rate_hz` via MAV_CMD_SET_MESSAGE_INTERVAL (waits for the ACK).

        `rate_hz = 0` stops the stream. The request is remembered and re-sent after a link gap or
        a vehicle restart.
        """
        if rate_hz < 0:
            raise ValueError(f"rate_hz must be >= 0, got {rate_hz}")
        msg_id = message_id(message)
        interval_us = -1.0 if rate_hz == 0 else US_PER_S / rate_hz  # -1 = disable per the spec
        self.command_long(
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us), timeout_s=timeout_s
        )
        with self._cond:
            self._intervals_us[msg_id] = interval_us

    def request_message(
        self, message: int | str, *, timeout_s: float = DEFAULT_ACK_TIMEOUT_S
    ) -> None:
        """Ask for one message now (MAV_CMD_REQUEST_MESSAGE), e.g. "HOME_POSITION"."""
        self.command_long(
            mavlink2.MAV_CMD_REQUEST_MESSAGE, (message_id(message),), timeout_s=timeout_s
        )

    # --- statistics / lifetime -------------------------------------------------------------------
    @property
    def gcs_heartbeats_sent(self) -> int:
        return self._endpoint.gcs_heartbeats_sent

    @property
    def bad_signature_count(self) -> int:
        return self._endpoint.bad_signature_count

    def close(self) -> None:
        if self._owns_endpoint:
            self._endpoint.close()

    def __enter__(self) -> VehicleLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FleetLink:
    """All vehicles of a run: one endpoint per distinct URL, one `VehicleLink` per spec.

    `specs` are `VehicleSpec`s or their text form (`URL` or `URL#SYSID`). Vehicles sharing a URL
    share one socket and are routed by system id. Signing link ids are 1, 2, ... per vehicle in
    spec order. One tlog (if `tlog_path`) records the traffic of every link.
    """

    def __init__(
        self,
        specs: Iterable[VehicleSpec | str],
        *,
        signing: SigningConfig | None = None,
        tlog_path: str | os.PathLike[str] | None = None,
        dialect: str = DEFAULT_DIALECT,
        source_system: int = GCS_SYSTEM_ID,
        source_component: int = GCS_COMPONENT_ID,
    ) -> None:
        parsed = [s if isinstance(s, VehicleSpec) else VehicleSpec.parse(s) for s in specs]
        if not parsed:
            raise ValueError("FleetLink needs at least one vehicle")
        self.tlog = TlogWriter(tlog_path) if tlog_path is not None else None
        self._endpoints: dict[str, _Endpoint] = {}
        self.vehicles: list[VehicleLink] = []
        try:
            for index, spec in enumerate(parsed):
                link_id = index + 1
                endpoint = self._endpoints.get(spec.url)
                if endpoint is None:
                    endpoint = _Endpoint(
                        spec.url,
                        dialect=dialect,
                        source_system=source_system,
                        source_component=source_component,
                        signing=signing,
                        signing_link_id=link_id,
                        tlog=self.tlog,
                    )
                    self._endpoints[spec.url] = endpoint
                link = VehicleLink(endpoint, spec.system_id, link_id, owns_endpoint=False)
                endpoint.attach(link)
                self.vehicles.append(link)
        except BaseException:
            self.close()
            raise
        for endpoint in self._endpoints.values():
            endpoint.start()

    def __len__(self) -> int:
        return len(self.vehicles)

    def __iter__(self) -> Iterator[VehicleLink]:
        return iter(self.vehicles)

    def __getitem__(self, index: int) -> VehicleLink:
        return self.vehicles[index]

    def wait_heartbeats(self, timeout_s: float) -> list[VehicleState]:
        """Wait (one shared deadline) for every vehicle.

        Raises `HeartbeatTimeoutError` naming every vehicle that did not answer."""
        deadline = time.monotonic() + timeout_s
        missing: list[str] = []
        states: list[VehicleState] = []
        for link in self.vehicles:
            try:
                states.append(link.wait_heartbeat(max(0.0, deadline - time.monotonic())))
            except HeartbeatTimeoutError as exc:
                missing.append(str(exc))
        if missing:
            raise HeartbeatTimeoutError(
                f"{len(missing)} of {len(self.vehicles)} vehicles did not answer:\n  "
                + "\n  ".join(missing)
            )
        return states

    def close(self) -> None:
        for endpoint in self._endpoints.values():
            endpoint.close()
        if self.tlog is not None:
            self.tlog.close()

    def __enter__(self) -> FleetLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
