"""Telemetry streams: which message goes out how often (sim seconds), and the MAVLink ways to
change that (SET/GET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM, REQUEST_MESSAGE).

ESSENTIAL messages (HEARTBEAT) cannot be silenced or re-timed from outside: a ground station finds
a vehicle by its heartbeat, so one datagram must not make it undiscoverable (PX4 refuses a
HEARTBEAT interval too).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from pymavlink import mavutil

from flight_sim.telemetry import BUILDERS, FAST_FRAMES, MESSAGES, FrameEncoder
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
    """The stream schedule of one vehicle.

    ``intervals_s`` holds the interval of every stream that is on, in the order they go out
    when due at once (dict order: that order fixes the sequence numbers). The send loop walks
    ``_plan``, one mutable row per stream built from it on every change: [next due (sim s),
    interval (s), message id, fields function, direct encoder, builder].
    """

    def __init__(self, ep: MavlinkVehicle) -> None:
        self._ep = ep
        link = ep.link
        self._mav = link.mav_out
        self._send_frames = link.send_frames
        self.intervals_s = dict(DEFAULT_INTERVALS_S)
        self._plan: list[list[Any]] = []
        self._encoders: dict[int, FrameEncoder] = {}
        self._signed = False
        self._bind_encoders()
        self._replan(dict.fromkeys(self.intervals_s, 0.0))
        self.next_any_due_s = 0.0

    def _bind_encoders(self) -> None:
        """Direct encoders bound to this link's ids and, when it signs, its signing state
        (every message in MESSAGES has one)."""
        mav = self._mav
        self._signed = bool(mav.signing.sign_outgoing)
        signing = mav.signing if self._signed else None
        self._encoders = {
            msg_id: f.encoder(mav.srcSystem, mav.srcComponent, signing)
            for msg_id, f in FAST_FRAMES.items()
        }
        if self._plan:
            self._replan(self._next_due_s())

    def _replan(self, next_due_s: dict[int, float]) -> None:
        self._plan = [
            [
                next_due_s[msg_id],
                interval_s,
                msg_id,
                MESSAGES[msg_id][1],
                self._encoders[msg_id],
                BUILDERS[msg_id],
            ]
            for msg_id, interval_s in self.intervals_s.items()
        ]

    def _next_due_s(self) -> dict[int, float]:
        return {row[2]: row[0] for row in self._plan}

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
        mav = self._mav
        if bool(mav.signing.sign_outgoing) is not self._signed:  # set after the link was made
            self._bind_encoders()
        next_any = math.inf
        ep = self._ep
        frames = []
        seq = mav.seq
        for row in self._plan:
            t = row[0]
            if now >= t:
                values = row[3](ep)
                if values is not None:  # None: nothing to report now, the schedule runs on
                    frames.append(row[4](values, seq))
                    seq = (seq + 1) & 0xFF
                # Keep the phase, but do not burst after a pause.
                interval_s = row[1]
                t = t + interval_s if now - t < interval_s else now + interval_s
                row[0] = t
            if t < next_any:
                next_any = t
        self.next_any_due_s = next_any
        if frames:
            mav.seq = seq
            self._send_frames(frames)

    def _send_due_packed(self, now: float) -> None:
        """``send_due`` through pymavlink's message objects: the same frames, slower (the
        reference the tests compare the direct encoders with)."""
        next_any = math.inf
        ep = self._ep
        for row in self._plan:
            t = row[0]
            if now >= t:
                msg = row[5](ep)
                if msg is not None:
                    ep.send(msg)
                interval_s = row[1]
                t = t + interval_s if now - t < interval_s else now + interval_s
                row[0] = t
            if t < next_any:
                next_any = t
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
            self._stop(msg_id)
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
        next_due_s = self._next_due_s()
        self.intervals_s[msg_id] = interval_s
        next_due_s[msg_id] = now
        self._replan(next_due_s)
        self.next_any_due_s = now

    def _stop(self, msg_id: int) -> None:
        if self.intervals_s.pop(msg_id, None) is not None:
            self._replan(self._next_due_s())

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
                self._stop(msg_id)
