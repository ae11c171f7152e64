"""Background setpoint streaming: re-send each vehicle's latest position target at a fixed rate,
or sample a moving target (a trajectory, `set_source`) at that rate.

PX4 leaves OFFBOARD (failsafe) when setpoints stop for ~0.5 s and refuses OFFBOARD unless they
arrive at > 2 Hz; ArduPilot GUIDED keeps the last target, but streaming also keeps the link's
failsafe happy. The streamer measures the rate it achieves per vehicle (target >= 10 Hz).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from uavctl.mavlink.commands import send_position_target_local_ned
from uavctl.mavlink.connection import LinkError, VehicleLink

DEFAULT_SETPOINT_RATE_HZ = 20.0
DEFAULT_RATE_WINDOW_S = 2.0


@dataclass(frozen=True)
class PositionTarget:
    """A position setpoint in the vehicle's local NED frame; yaw_deg None = keep heading.
    `velocity_ned_m_s` (north, east, down) is sent as the velocity feed-forward (then no yaw)."""

    north_m: float
    east_m: float
    down_m: float
    yaw_deg: float | None = None
    velocity_ned_m_s: tuple[float, float, float] | None = None


TargetSource = Callable[[], PositionTarget]
"""The target to send now (called by the streaming thread at every send)."""


@dataclass
class _Track:
    target: PositionTarget | None = None
    source: TargetSource | None = None
    sent_count: int = 0
    send_errors: int = 0
    started_s: float | None = None  # when the current streaming episode began
    recent_s: deque[float] | None = None


class SetpointStreamer:
    """One daemon thread streaming SET_POSITION_TARGET_LOCAL_NED to every vehicle with a target.

    `set_target()` also sends once immediately, so a new target has no streaming latency.
    """

    def __init__(
        self,
        rate_hz: float = DEFAULT_SETPOINT_RATE_HZ,
        *,
        rate_window_s: float = DEFAULT_RATE_WINDOW_S,
    ) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.rate_hz = rate_hz
        self.rate_window_s = rate_window_s
        self._lock = threading.Lock()
        self._tracks: dict[VehicleLink, _Track] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="setpoint-streamer", daemon=True)
        self._thread.start()

    def set_target(self, link: VehicleLink, target: PositionTarget) -> None:
        with self._lock:
            track = self._track(link)
            track.target = target
            track.source = None
        self._send(link, track, target)

    def set_source(self, link: VehicleLink, source: TargetSource) -> None:
        """Stream `source()` (sampled at every send, e.g. a trajectory) instead of a fixed target;
        sends its first sample now. `set_target` or `clear` ends it."""
        target = source()
        with self._lock:
            track = self._track(link)
            track.target = target
            track.source = source
        self._send(link, track, target)

    def _track(self, link: VehicleLink) -> _Track:
        """The link's track (lock held); a new streaming episode starts if it was idle."""
        track = self._tracks.setdefault(link, _Track(recent_s=deque()))
        if track.target is None:
            track.started_s = time.monotonic()
            track.recent_s = deque()
        return track

    def clear(self, link: VehicleLink) -> None:
        """Stop streaming to `link` (e.g. before HOLD/LAND or an ArduPilot NAV_TAKEOFF)."""
        with self._lock:
            track = self._tracks.get(link)
            if track is not None:
                track.target = None
                track.source = None

    def target(self, link: VehicleLink) -> PositionTarget | None:
        with self._lock:
            track = self._tracks.get(link)
            return None if track is None else track.target

    def sent_count(self, link: VehicleLink) -> int:
        with self._lock:
            track = self._tracks.get(link)
            return 0 if track is None else track.sent_count

    def achieved_rate_hz(self, link: VehicleLink) -> float:
        """Setpoints sent per second to `link` over the last `rate_window_s` (0 when idle)."""
        now = time.monotonic()
        with self._lock:
            track = self._tracks.get(link)
            if track is None or track.recent_s is None or track.started_s is None:
                return 0.0
            self._prune(track, now)
            span_s = min(self.rate_window_s, now - track.started_s)
            return len(track.recent_s) / span_s if span_s > 0 else 0.0

    def _prune(self, track: _Track, now: float) -> None:
        assert track.recent_s is not None
        while track.recent_s and track.recent_s[0] < now - self.rate_window_s:
            track.recent_s.popleft()

    def _send(self, link: VehicleLink, track: _Track, target: PositionTarget) -> None:
        try:
            send_position_target_local_ned(
                link,
                target.north_m,
                target.east_m,
                target.down_m,
                target.yaw_deg,
                velocity_ned_m_s=target.velocity_ned_m_s,
            )
        except (LinkError, OSError):
            with self._lock:
                track.send_errors += 1
            return
        now = time.monotonic()
        with self._lock:
            track.sent_count += 1
            if track.recent_s is not None:
                track.recent_s.append(now)
                self._prune(track, now)

    def _run(self) -> None:
        period_s = 1.0 / self.rate_hz
        next_s = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                work = [
                    (link, t, t.target, t.source)
                    for link, t in self._tracks.items()
                    if t.target is not None
                ]
            for link, track, target, source in work:
                if source is not None:
                    try:  # outside the lock: a trajectory sample is pure
                        target = source()
                    except Exception:  # the thread must live: resend the last target
                        with self._lock:
                            track.send_errors += 1
                        source = None
                if source is not None:
                    with self._lock:
                        if track.source is not source:  # replaced meanwhile: send the new one
                            continue
                        track.target = target
                self._send(link, track, target)
            next_s += period_s
            now = time.monotonic()
            if next_s < now - period_s:  # fell behind (loaded machine): re-anchor, no burst
                next_s = now
            self._stop.wait(max(0.0, next_s - now))

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def __enter__(self) -> SetpointStreamer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
