"""Fleet supervision for the controller: the vehicles' links, their state, and the vehicle clock.

- `VehicleClock`: elapsed vehicle time (ms) from `time_boot_ms`; any live vehicle takes over as
  its reference, so a vehicle that falls silent (not yet marked lost) does not stall an instant.
- `Fleet`: one `FleetVehicle` per UAV; marks vehicles lost / rejoining / back, reads their
  reported positions in the scenario frame, streams their setpoints, and notices a vehicle that
  left the position-following mode (HOLD, failsafe, …) or does not move towards its goal.

The instant loop itself lives in `uavctl.controller`.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

from uavctl.mavlink import (
    FleetLink,
    HomePosition,
    LinkError,
    PositionTarget,
    ScenarioFrame,
    SetpointStreamer,
    VehicleFrame,
    VehicleLink,
    set_parameter,
)
from uavctl.mavlink.commands import get_parameter, mode_name
from uavctl.mavlink.profiles import FlightMode, profile_for
from uavctl.mavlink.takeoff import start_take_off
from uavctl.mavlink.telemetry import Flavour
from uavctl.recording import RunRecorder
from uavctl.trajectory import MotionLimits, SegmentTrajectory

TELEMETRY_RATE_HZ = 10.0  # LOCAL_POSITION_NED, GLOBAL_POSITION_INT (vehicle time)
ECHO_RATE_HZ = 10.0  # POSITION_TARGET_LOCAL_NED: the target the vehicle follows (vehicle time)
HOME_REQUEST_RATE_HZ = 0.5
HOME_WAIT_S = 10.0
REJOIN_HEIGHT_TOLERANCE_M = 5.0
ECHO_MATCH_TOLERANCE_M = 0.5  # an echoed target this close to the commanded one is "the same"
# A vehicle not in its position-following mode for this long (wall) is reported: a failsafe or
# an operator took it over. Long enough for a mode switch to show in the next heartbeats.
MODE_GRACE_S = 3.0
# In the transit, a vehicle whose distance to its goal has not shrunk by PROGRESS_MIN_M within
# this long (wall) is reported as not moving.
NOT_MOVING_S = 15.0
PROGRESS_MIN_M = 1.0
# A vehicle this close to its transit goal has arrived and waits for the others: not stalled
# (at 1x a 6 km transit of the others takes minutes); flight_phases counts it as arrived.
AT_GOAL_M = 5.0
MS_PER_S = 1000.0
# A UAV must fly one scenario step (e.g. 50 m) within one instant (e.g. 5 s), accelerating and
# braking included: the vehicle's horizontal speed limit is raised to this multiple of the
# scenario's mean speed when it is lower (never lowered).
SPEED_LIMIT_MARGIN = 1.5


class LinkStatus(StrEnum):
    OK = "ok"
    LOST = "lost"
    REJOINING = "rejoining"  # answered again; climbing / switching mode, not moved by the planner
    NOT_FOLLOWING = "not_following"  # answers, but left the position mode (HOLD, failsafe, …)


class RunAbortedError(RuntimeError):
    """The run could not go on (vehicle time stopped, take-off or transit timed out)."""


class VehicleStalledError(RuntimeError):
    """A vehicle does not follow its setpoints (wrong mode, or not moving); names it."""


class VehicleClock:
    """Elapsed vehicle time (ms) from `time_boot_ms`: one reference vehicle at a time, which any
    live vehicle takes over without a stall.

    The elapsed time adds the forward steps of the reference vehicle only (so instants are timed
    by one clock, even when vehicles run in separate simulators that drift apart). Every other
    live vehicle's forward steps since the reference last stepped are kept as a credit: when the
    reference is lost, or silent for `SWITCH_AFTER_S` of wall time, the live vehicle with the
    largest credit becomes the reference and its credit is added, so the time the old reference
    missed is not lost (issue 14.5: losing vehicle 0 stretched that instant to the lost-timeout).
    A restarted vehicle (clock back by more than a second) or one back from lost adds nothing.

    `stalled_s()` counts wall seconds since the elapsed time last advanced, from the first
    `update` after `start_stall_timer()` (the controller calls it when it starts ticking the
    clock, not when the clock is made: a long take-off is not a stall).
    """

    REBOOT_BACKSTEP_MS = 1000
    SWITCH_AFTER_S = 0.5  # wall: > a few telemetry periods at any sim speed
    RATE_WINDOW_S = 2.0  # wall, over which `now_s` measures vehicle seconds per wall second
    MAX_EXTRAPOLATION_S = 0.5  # vehicle s: `now_s` never runs further ahead of the last update

    def __init__(self) -> None:
        self.elapsed_ms = 0.0
        self.reference: int | None = None
        self._last_ms: dict[int, int] = {}
        self._credit_ms: dict[int, float] = {}
        self._was_alive: dict[int, bool] = {}
        self._reference_step_s = time.monotonic()
        self.last_advance_monotonic_s: float | None = None
        # (elapsed vehicle s, monotonic s of that update, vehicle s per wall s): one tuple, so
        # the streaming thread reads a consistent anchor without a lock
        self._anchor = (0.0, time.monotonic(), 1.0)
        self._advances: deque[tuple[float, float]] = deque()  # (monotonic s, elapsed ms)

    def start_stall_timer(self) -> None:
        self.last_advance_monotonic_s = None

    def update(self, boot_times_ms: list[int | None], alive: list[bool]) -> float:
        now_s = time.monotonic()
        live = []
        for j, (ms, a) in enumerate(zip(boot_times_ms, alive, strict=True)):
            was_alive = self._was_alive.get(j, False)
            self._was_alive[j] = a
            if ms is None or not a:
                continue
            live.append(j)
            last = self._last_ms.get(j)
            restarted = last is not None and ms + self.REBOOT_BACKSTEP_MS < last
            if last is None or restarted or not was_alive:
                self._last_ms[j], self._credit_ms[j] = ms, 0.0  # (re)joins without a step
            elif ms > last:
                self._credit_ms[j] += ms - last
                self._last_ms[j] = ms
        before = self.elapsed_ms
        ref = self.reference
        if ref in live and self._credit_ms[ref] > 0:
            self._advance(self._credit_ms[ref], now_s)
        elif ref not in live or now_s - self._reference_step_s > self.SWITCH_AFTER_S:
            takers = [j for j in live if j != ref and self._credit_ms[j] > 0]
            if takers:
                best = max(takers, key=lambda j: self._credit_ms[j])
                self.reference = best
                self._advance(self._credit_ms[best], now_s)
            elif ref not in live and live:
                self.reference = live[0]
                self._reference_step_s = now_s
        if self.elapsed_ms > before or self.last_advance_monotonic_s is None:
            self.last_advance_monotonic_s = now_s
        if self.elapsed_ms > before:
            self._set_anchor(now_s)
        return self.elapsed_ms

    def _set_anchor(self, now_s: float) -> None:
        advances = self._advances
        advances.append((now_s, self.elapsed_ms))
        while len(advances) > 2 and advances[0][0] < now_s - self.RATE_WINDOW_S:
            advances.popleft()
        rate = self._anchor[2]
        span_s = now_s - advances[0][0]
        if span_s > 0.1 * self.RATE_WINDOW_S:
            rate = (self.elapsed_ms - advances[0][1]) / MS_PER_S / span_s
        self._anchor = (self.elapsed_ms / MS_PER_S, now_s, rate)

    def now_s(self) -> float:
        """Elapsed vehicle time now (s), between updates extrapolated at the measured sim speed
        (at most `MAX_EXTRAPOLATION_S` ahead): telemetry gives the vehicle clock at 10 Hz, the
        setpoint stream samples trajectories at 20 Hz of wall time. Safe from other threads."""
        elapsed_s, at_s, rate = self._anchor
        ahead_s = rate * (time.monotonic() - at_s)
        return elapsed_s + min(max(ahead_s, 0.0), self.MAX_EXTRAPOLATION_S)

    def _advance(self, step_ms: float, now_s: float) -> None:
        self.elapsed_ms += step_ms
        for j in self._credit_ms:
            self._credit_ms[j] = 0.0
        self._reference_step_s = now_s

    def stalled_s(self) -> float:
        if self.last_advance_monotonic_s is None:
            return 0.0
        return time.monotonic() - self.last_advance_monotonic_s


@dataclass
class FleetVehicle:
    index: int
    link: VehicleLink
    frame: VehicleFrame
    flavour: Flavour
    status: LinkStatus = LinkStatus.OK
    reboot_count: int = 0
    last_xyz_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    commanded_xyz_m: tuple[float, float, float] | None = None
    rejoin_target_height_m: float = math.nan
    echoes: bool = False  # the vehicle streams POSITION_TARGET_LOCAL_NED
    accel_limit_m_s2: float | None = None  # its horizontal acceleration limit (None: unread)
    out_of_mode_since_s: float | None = None  # wall, first heartbeat in another mode
    goal_xyz_m: tuple[float, float, float] | None = None  # transit goal (progress check)
    best_goal_distance_m: float = math.inf
    progress_monotonic_s: float = field(default_factory=time.monotonic)

    @property
    def label(self) -> str:
        return f"vehicle {self.index} ({self.link.name})"

    def mode_text(self) -> str:
        return mode_name(self.flavour, self.link.state().custom_mode)


class Fleet:
    """The vehicles of one run, supervised tick by tick by the controller."""

    def __init__(
        self,
        fleet_link: FleetLink,
        streamer: SetpointStreamer,
        recorder: RunRecorder,
        frame: ScenarioFrame,
        *,
        altitude_m: float,
        lost_timeout_s: float,
        flavour: Flavour | None,
        speed_limit_m_s: float,
        note: Callable[[str], None],
        read_accel_limit: bool = False,
    ) -> None:
        self.fleet_link = fleet_link
        self.streamer = streamer
        self.recorder = recorder
        self.frame = frame
        self.altitude_m = altitude_m
        self.lost_timeout_s = lost_timeout_s
        self.flavour = flavour
        self.speed_limit_m_s = speed_limit_m_s
        self.note = note
        self.read_accel_limit = read_accel_limit  # for trajectories: costs a read per vehicle
        self.vehicles: list[FleetVehicle] = []
        self.clock = VehicleClock()
        self.lost_events = 0

    # --- set-up ---
    def connect(self) -> None:
        for j, link in enumerate(self.fleet_link.vehicles):
            flavour = Flavour(self.flavour or link.state().flavour or Flavour.PX4)
            echoes = self._setup(j, link, flavour)
            frame = self.frame.vehicle_frame(self._home(link))
            v = FleetVehicle(j, link, frame, flavour, echoes=echoes)
            if self.read_accel_limit:
                v.accel_limit_m_s2 = self._read_accel_limit(j, link, flavour)
            self.vehicles.append(v)
            self.recorder.event(
                "connected",
                vehicle=j,
                name=link.name,
                flavour=str(v.flavour),
                home_xyz_m=v.frame.origin_xyz_m,
                setpoint_echo=v.echoes,
            )

    def _setup(self, index: int, link: VehicleLink, flavour: Flavour) -> bool:
        """Telemetry streams and the speed limit; returns whether the vehicle echoes targets."""
        for name in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
            link.request_message_interval(name, TELEMETRY_RATE_HZ)
        self._raise_speed_limit(link, flavour)
        try:  # optional: not every vehicle streams the target it follows
            link.request_message_interval("POSITION_TARGET_LOCAL_NED", ECHO_RATE_HZ)
            return True
        except (LinkError, TimeoutError) as exc:
            self.recorder.event("no_setpoint_echo", vehicle=index, error=str(exc))
            return False

    def _home(self, link: VehicleLink) -> HomePosition:
        # A fresh HOME_POSITION: after a restart the old one may still be cached for a moment.
        homes_before = link.message_count("HOME_POSITION")
        link.request_message_interval("HOME_POSITION", HOME_REQUEST_RATE_HZ)
        link.request_message("HOME_POSITION")
        state = link.wait_for(
            lambda s: (
                s.home is not None
                and s.has_local_position
                and link.message_count("HOME_POSITION") > homes_before
            ),
            HOME_WAIT_S,
            "HOME_POSITION",
        )
        assert state.home is not None
        return state.home

    def _raise_speed_limit(self, link: VehicleLink, flavour: Flavour) -> None:
        """Let the vehicle fly one scenario step per instant; log (not fail) if it refuses."""
        param = profile_for(flavour).speed_limit
        wanted_m_s = self.speed_limit_m_s
        try:
            now_m_s = param.to_m_s(set_parameter(link, param.name, param.to_units(wanted_m_s)))
        except LinkError as exc:
            self.recorder.event("speed_limit", name=link.name, param=param.name, error=str(exc))
            return
        self.recorder.event(
            "speed_limit",
            name=link.name,
            param=param.name,
            value_m_s=now_m_s,
            wanted_m_s=wanted_m_s,
        )
        if now_m_s < wanted_m_s - 1e-3:
            self.note(f"{link.name}: {param.name} stays at {now_m_s:g} m/s (< {wanted_m_s:g})")

    def _read_accel_limit(self, index: int, link: VehicleLink, flavour: Flavour) -> float | None:
        """The vehicle's horizontal acceleration limit (m/s²), or None when it does not answer
        (its trajectories are then flown as step setpoints: nothing is assumed)."""
        param = profile_for(flavour).accel_limit
        try:
            value = param.to_m_s(get_parameter(link, param.name, timeout_s=0.5, attempts=2))
        except LinkError as exc:
            self.recorder.event("accel_limit", vehicle=index, param=param.name, error=str(exc))
            return None
        self.recorder.event("accel_limit", vehicle=index, param=param.name, value_m_s2=value)
        return value if value > 0 else None

    # --- telemetry ---
    def reported_xyz(self, v: FleetVehicle) -> tuple[float, float, float]:
        """Scenario (x, y, z) of the latest LOCAL_POSITION_NED; the last known one if lost."""
        if v.status is not LinkStatus.LOST:
            s = v.link.state()
            if s.has_local_position and s.home is not None:
                v.last_xyz_m = v.frame.ned_to_xyz(s.north_m, s.east_m, s.down_m)
        return v.last_xyz_m

    def echoed_xyz(self, v: FleetVehicle) -> tuple[float, float, float] | None:
        """The target the vehicle reports following (POSITION_TARGET_LOCAL_NED), scenario frame."""
        msg = v.link.latest_message("POSITION_TARGET_LOCAL_NED")
        if msg is None:
            return None
        return v.frame.ned_to_xyz(msg.x, msg.y, msg.z)

    def echo_count(self, v: FleetVehicle) -> int:
        return v.link.message_count("POSITION_TARGET_LOCAL_NED")

    def boot_time_s(self, v: FleetVehicle) -> float:
        """The vehicle's own clock (time_boot_ms of its latest position message), seconds."""
        ms = v.link.state().time_boot_ms
        return math.nan if ms is None else ms / MS_PER_S

    def send(self, v: FleetVehicle, xyz_m: tuple[float, float, float]) -> None:
        v.commanded_xyz_m = xyz_m
        self.streamer.set_target(v.link, PositionTarget(*v.frame.xyz_to_ned(*xyz_m)))

    def reported_velocity_ned(self, v: FleetVehicle) -> tuple[float, float, float]:
        """The latest LOCAL_POSITION_NED velocity (vehicle NED, m/s); NaN until one came."""
        s = v.link.state()
        return (s.vn_m_s, s.ve_m_s, s.vd_m_s)

    def send_trajectory(
        self,
        v: FleetVehicle,
        goal_xyz_m: tuple[float, float, float],
        start_xyz_m: tuple[float, float, float],
        *,
        limits: MotionLimits,
        arrive_by_s: float,
        lead_s: float,
    ) -> SegmentTrajectory:
        """Stream a `SegmentTrajectory` start → goal (position + velocity feed-forward), planned
        in the vehicle's own NED frame on the vehicle clock; the commanded point is the goal.

        Sampled `lead_s` ahead of the vehicle clock: the autopilot's velocity and attitude loops
        follow a reference with a lag of a few tenths of a second, which the lead takes out
        (the reference ends at rest on the goal either way)."""
        v.commanded_xyz_m = goal_xyz_m
        start = v.frame.xyz_to_ned(*start_xyz_m)
        goal = v.frame.xyz_to_ned(*goal_xyz_m)
        velocity = self.reported_velocity_ned(v)
        distance_m = math.dist(start, goal)
        v0_along = 0.0
        if distance_m > 0 and all(math.isfinite(c) for c in velocity):
            v0_along = (
                sum((g - s) * c for g, s, c in zip(goal, start, velocity, strict=True)) / distance_m
            )
        clock = self.clock
        trajectory = SegmentTrajectory(
            start,
            goal,
            t0_s=clock.now_s(),
            limits=limits,
            arrive_by_s=arrive_by_s,
            v0_along_m_s=v0_along,
        )

        def sample() -> PositionTarget:
            at = trajectory.sample(clock.now_s() + lead_s)
            return PositionTarget(*at.position_m, velocity_ned_m_s=at.velocity_m_s)

        self.streamer.set_source(v.link, sample)
        return trajectory

    def position_errors_m(self) -> list[float]:
        out = []
        for v in self.vehicles:
            cmd = v.commanded_xyz_m
            out.append(math.nan if cmd is None else math.dist(cmd, self.reported_xyz(v)))
        return out

    # --- supervision ---
    def tick(self) -> float:
        """Supervise links, advance the vehicle clock; returns elapsed vehicle ms."""
        self.supervise()
        states = [v.link.state() for v in self.vehicles]
        alive = [
            v.status is not LinkStatus.LOST and not v.link.is_lost(self.lost_timeout_s)
            for v in self.vehicles
        ]
        return self.clock.update([s.time_boot_ms for s in states], alive)

    def supervise(self) -> None:
        """Mark lost vehicles, start rejoining returned ones, finish rejoins at altitude."""
        for v in self.vehicles:
            state = v.link.state()
            lost = v.link.is_lost(self.lost_timeout_s)
            rebooted = state.reboot_count != v.reboot_count
            if v.status is not LinkStatus.LOST and lost:
                v.status = LinkStatus.LOST
                v.out_of_mode_since_s = None
                self.lost_events += 1
                self.recorder.event("lost", vehicle=v.index, name=v.link.name, xyz_m=v.last_xyz_m)
                self.note(f"{v.label} LOST")
                continue
            if (v.status is LinkStatus.LOST and not lost) or (rebooted and not lost):
                v.reboot_count = state.reboot_count
                self._rejoin(v)
            elif v.status is LinkStatus.REJOINING:
                xyz = self.reported_xyz(v)
                if abs(xyz[2] - v.rejoin_target_height_m) <= REJOIN_HEIGHT_TOLERANCE_M:
                    v.status = LinkStatus.OK
                    self.recorder.event("rejoined", vehicle=v.index, xyz_m=xyz)
                    self.note(f"{v.label} back in the formation")
            self._check_mode(v)

    def _check_mode(self, v: FleetVehicle) -> None:
        """Notice (within MODE_GRACE_S) a vehicle that left its position-following mode."""
        if v.status not in (LinkStatus.OK, LinkStatus.NOT_FOLLOWING):
            return
        following = profile_for(v.flavour).is_mode(FlightMode.POSITION, v.link.state().custom_mode)
        now = time.monotonic()
        if following:
            v.out_of_mode_since_s = None
            if v.status is LinkStatus.NOT_FOLLOWING:
                v.status = LinkStatus.OK
                self.recorder.event("following_again", vehicle=v.index, mode=v.mode_text())
                self.note(f"{v.label} follows setpoints again ({v.mode_text()})")
            return
        if v.out_of_mode_since_s is None:
            v.out_of_mode_since_s = now
        if v.status is LinkStatus.OK and now - v.out_of_mode_since_s >= MODE_GRACE_S:
            v.status = LinkStatus.NOT_FOLLOWING
            text = self.stall_text(v, "left the position mode")
            self.recorder.event(
                "not_following", vehicle=v.index, mode=v.mode_text(), xyz_m=self.reported_xyz(v)
            )
            self.note(text)

    def stall_text(self, v: FleetVehicle, what: str) -> str:
        """One line naming the vehicle, its mode and its true distance to where it should be."""
        xyz = self.reported_xyz(v)
        goal = v.goal_xyz_m or v.commanded_xyz_m
        where = "" if goal is None else f", {math.dist(goal, xyz):.0f} m from its goal"
        wanted = profile_for(v.flavour).mode(FlightMode.POSITION).name
        return f"{v.label} {what}: mode {v.mode_text()} (not {wanted}){where}"

    def check_transit_progress(self) -> None:
        """Raise `VehicleStalledError` for a vehicle that is out of mode or does not approach."""
        now = time.monotonic()
        for v in self.vehicles:
            if v.status is LinkStatus.NOT_FOLLOWING:
                raise VehicleStalledError(self.stall_text(v, "stopped following setpoints"))
            if v.status is not LinkStatus.OK or v.goal_xyz_m is None:
                continue
            d = math.dist(v.goal_xyz_m, self.reported_xyz(v))
            if d <= AT_GOAL_M:
                v.best_goal_distance_m = min(v.best_goal_distance_m, d)
                v.progress_monotonic_s = now
            elif d < v.best_goal_distance_m - PROGRESS_MIN_M:
                v.best_goal_distance_m = d
                v.progress_monotonic_s = now
            elif now - v.progress_monotonic_s > NOT_MOVING_S:
                raise VehicleStalledError(
                    self.stall_text(v, f"has not moved towards its goal for {NOT_MOVING_S:.0f} s")
                )

    def set_goals(self, goals: list[tuple[float, float, float]]) -> None:
        now = time.monotonic()
        for v, goal in zip(self.vehicles, goals, strict=True):
            v.goal_xyz_m = goal
            v.best_goal_distance_m = math.inf
            v.progress_monotonic_s = now

    def clear_goals(self) -> None:
        for v in self.vehicles:
            v.goal_xyz_m = None

    def _rejoin(self, v: FleetVehicle) -> None:
        self.recorder.event("returned", vehicle=v.index, name=v.link.name)
        self.note(f"{v.label} answers again; rejoining")
        try:
            v.echoes = self._setup(v.index, v.link, v.flavour)
            v.frame = self.frame.vehicle_frame(self._home(v.link))
            home_height_m = v.frame.origin_xyz_m[2]
            plan = start_take_off(
                v.link, self.streamer, self.altitude_m - home_height_m, flavour=v.flavour
            )
            v.status = LinkStatus.REJOINING
            v.out_of_mode_since_s = None
            v.rejoin_target_height_m = self.altitude_m
            v.last_xyz_m = self.reported_xyz(v)
            if not plan.launched:  # already flying: hold where it is at the working altitude
                x, y, _ = v.last_xyz_m
                self.send(v, (x, y, self.altitude_m))
        except (TimeoutError, RuntimeError) as exc:
            # stays lost-like; retried when it is lost and comes back again, or next reboot
            v.status = LinkStatus.LOST
            self.recorder.event("rejoin_failed", vehicle=v.index, error=str(exc))
            self.note(f"{v.label}: rejoin failed: {exc}")
