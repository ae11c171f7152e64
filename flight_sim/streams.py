"""Telemetry streams: which message goes out how often (sim seconds), and the MAVLink ways to
change that (SET/GET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM, REQUEST_MESSAGE).

ESSENTIAL messages (HEARTBEAT) cannot be silenced or re-timed from outside: a ground station finds
a vehicle by its heartbeat, so one datagram must not make it undiscoverable (PX4 refuses a
HEARTBEAT interval too).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink import mavutil

from flight_sim.telemetry import BUILDERS, FAST_FRAMES
from flight_sim.vehicle import CONTROL_DT_S

if TYPE_CHECKING:
    from flight_sim.mavlink_endpoint import MavlinkVehicle

M = mavutil.mavlink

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
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}
# Streams that are off until SET_MESSAGE_INTERVAL asks for them (their default is off):
# POSITION_TARGET_LOCAL_NED, the target the autopilot follows, sent only while it follows one.
ON_REQUEST: frozenset[int] = frozenset({M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED})
# Streams nobody may stop or re-time.
ESSENTIAL: frozenset[int] = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT})
# REQUEST_DATA_STREAM's stream ids -> the messages they carry here.
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        M.MAVLINK_MSG_ID_MISSION_CURRENT,
    ),
    M.MAV_DATA_STREAM_POSITION: (
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_HOME_POSITION),
}


class Streams:
    """The stream schedule of one vehicle."""

    def __init__(self, ep: MavlinkVehicle) -> None:
        self._ep = ep
        self.intervals_s = dict(DEFAULT_INTERVALS_S)
        self._next_due_s = dict.fromkeys(self.intervals_s, 0.0)
        self.next_any_due_s = 0.0

    def send_message(self, msg_id: int) -> bool:
        """Send one message now (REQUEST_MESSAGE and the streams). False if not available."""
        builder = BUILDERS.get(msg_id)
        msg = None if builder is None else builder(self._ep)
        if msg is None:
            return False
        self._ep.send(msg)
        return True

    def send_due(self, now: float) -> None:
        """Send what is due at ``now``; the caller checks ``now >= next_any_due_s`` first."""
        next_any = math.inf
        due = self._next_due_s
        ep = self._ep
        send = ep.send
        link = ep.link
        fast = {} if link.signing else FAST_FRAMES  # a signed frame goes through pymavlink
        for msg_id, interval_s in self.intervals_s.items():
            t = due[msg_id]
            if now >= t:
                encoder = fast.get(msg_id)
                if encoder is not None:
                    link.send_frame(encoder.frame(ep))
                else:
                    msg = BUILDERS[msg_id](ep)
                    if msg is not None:  # None: nothing to report now, the schedule runs on
                        send(msg)
                # Keep the phase, but do not burst after a pause.
                t = t + interval_s if now - t < interval_s else now + interval_s
                due[msg_id] = t
            next_any = min(next_any, t)
        self.next_any_due_s = next_any

    def set_interval(self, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: −1 off, 0 default, > 0 µs. Returns the MAV_RESULT."""
        known = msg_id in DEFAULT_INTERVALS_S or msg_id in ON_REQUEST
        if not known or not math.isfinite(interval_us):
            return M.MAV_RESULT_DENIED
        if msg_id in ESSENTIAL:
            # Back to the default is harmless; anything else would let one datagram hide the
            # vehicle (stopped, or re-timed beyond any ground station's link timeout).
            if interval_us == 0:
                self._set(msg_id, DEFAULT_INTERVALS_S[msg_id])
                return M.MAV_RESULT_ACCEPTED
            return self._ep.profile.essential_interval_result
        if interval_us == -1 or (interval_us == 0 and msg_id in ON_REQUEST):
            self.intervals_s.pop(msg_id, None)
            self._next_due_s.pop(msg_id, None)
        elif interval_us == 0:
            self._set(msg_id, DEFAULT_INTERVALS_S[msg_id])
        elif interval_us > 0:
            self._set(msg_id, max(interval_us * 1e-6, CONTROL_DT_S))
        else:
            return M.MAV_RESULT_DENIED
        return M.MAV_RESULT_ACCEPTED

    def get_interval_us(self, msg_id: int) -> int:
        """MAV_CMD_GET_MESSAGE_INTERVAL's answer: 0 not available, −1 off, else µs."""
        if msg_id not in DEFAULT_INTERVALS_S and msg_id not in ON_REQUEST:
            return 0
        interval_s = self.intervals_s.get(msg_id)
        return -1 if interval_s is None else int(interval_s * 1e6)

    def _set(self, msg_id: int, interval_s: float) -> None:
        now = self._ep.sim_time_s
        self.intervals_s[msg_id] = interval_s
        self._next_due_s[msg_id] = now
        self.next_any_due_s = now

    def handle_data_stream(self, stream_id: int, rate_hz: int, start: int) -> None:
        ids = (
            DEFAULT_INTERVALS_S.keys()
            if stream_id == M.MAV_DATA_STREAM_ALL
            else (DATA_STREAMS.get(stream_id, ()))
        )
        for msg_id in ids:
            if msg_id in ESSENTIAL:
                continue  # the heartbeat is not a data stream
            if start and rate_hz > 0:
                self._set(msg_id, max(1.0 / rate_hz, CONTROL_DT_S))
            else:
                self.intervals_s.pop(msg_id, None)
                self._next_due_s.pop(msg_id, None)
