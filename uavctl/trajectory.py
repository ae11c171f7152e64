"""Time-parametrised setpoints for one instant's move (position + velocity feed-forward).

A step setpoint (the goal, repeated) makes the autopilot brake to a stop at every goal on its own
braking law, and a rest-to-rest hop of a full scenario step is then slower than an instant (see
docs/controller.md, "Trajectory setpoints"). `SegmentTrajectory` is what a companion computer
streams instead: the straight segment from where the vehicle is to the commanded goal, flown on a
speed- and acceleration-limited trapezoid that starts at the vehicle's speed along the segment
and ends at rest on the goal. The controller samples it at the setpoint rate and sends both the
position and the velocity (SET_POSITION_TARGET_LOCAL_NED with the velocity bits enabled), so the
autopilot's position loop only corrects the small tracking error instead of the whole hop.

Coordinates are any Cartesian frame in metres whose third axis is vertical (the vehicle's local
NED or the scenario's x/y/height); times are seconds on one clock (the controller uses vehicle
time). Pure: no I/O, no clock of its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]

HOLD_DISTANCE_M = 1e-3  # a move shorter than this is a hold at the goal
_BISECT_ITERATIONS = 60
_MIN_CRUISE_M_S = 1e-3


@dataclass(frozen=True)
class MotionLimits:
    """What the trajectory may ask of the vehicle (below the autopilot's own limits, so that
    its position loop keeps authority to correct the tracking error)."""

    max_speed_h_m_s: float
    max_accel_m_s2: float  # along the segment, speeding up and braking alike
    max_speed_v_m_s: float = 2.0  # vertical: the slower of climb and descent

    def __post_init__(self) -> None:
        if not (self.max_speed_h_m_s > 0 and self.max_accel_m_s2 > 0 and self.max_speed_v_m_s > 0):
            raise ValueError(f"limits must be > 0: {self}")


@dataclass(frozen=True)
class TrajectorySample:
    position_m: Vec3
    velocity_m_s: Vec3


@dataclass(frozen=True)
class _Phase:
    """Constant acceleration along the segment from `t_s` (relative to the start) for
    `duration_s`, starting at arc length `s_m` and speed `v_m_s`."""

    t_s: float
    duration_s: float
    s_m: float
    v_m_s: float
    accel_m_s2: float


def _phases(distance_m: float, v0_m_s: float, cruise_m_s: float, accel_m_s2: float) -> list[_Phase]:
    """Trapezoid from speed v0 to rest over `distance_m`: reach `cruise_m_s` (or the highest
    speed the distance allows), hold it, brake at `accel_m_s2`. Needs v0² ≤ 2·a·distance."""
    a = accel_m_s2
    if v0_m_s > cruise_m_s:  # slow down to the cruise speed first
        peak = cruise_m_s
    else:  # a triangle when the distance is too short to reach the cruise speed
        peak = min(cruise_m_s, math.sqrt(a * distance_m + 0.5 * v0_m_s * v0_m_s))
    first_s = abs(peak - v0_m_s) / a
    first_m = abs(peak * peak - v0_m_s * v0_m_s) / (2.0 * a)
    last_s = peak / a
    last_m = peak * peak / (2.0 * a)
    cruise_m = max(0.0, distance_m - first_m - last_m)
    cruise_s = cruise_m / peak if peak > 0 else 0.0
    out = []
    t = s = 0.0
    for duration, v_start, acc in (
        (first_s, v0_m_s, a if peak >= v0_m_s else -a),
        (cruise_s, peak, 0.0),
        (last_s, peak, -a),
    ):
        if duration > 0:
            out.append(_Phase(t, duration, s, v_start, acc))
            t += duration
            s += v_start * duration + 0.5 * acc * duration * duration
    return out


def _duration_s(phases: list[_Phase]) -> float:
    return phases[-1].t_s + phases[-1].duration_s if phases else 0.0


class SegmentTrajectory:
    """The straight segment `start_m` → `goal_m`, started at `t0_s`.

    `v0_along_m_s` is the vehicle's speed along the segment at the start (its velocity projected
    on the direction of the goal); it is clamped to [0, what it can brake from within the
    distance], so the reference never leaves the segment (a vehicle moving away from the goal is
    brought back by the autopilot's own position loop).

    The profile is the slowest trapezoid that reaches the goal at rest by `arrive_by_s` (gentler
    than necessary is not asked of the vehicle), or the fastest the limits allow when that is too
    late; `arrive_by_s=None` always takes the fastest. Before `t0_s` the sample is the start,
    from the arrival on the goal with zero velocity.
    """

    def __init__(
        self,
        start_m: Vec3,
        goal_m: Vec3,
        *,
        t0_s: float,
        limits: MotionLimits,
        arrive_by_s: float | None = None,
        v0_along_m_s: float = 0.0,
    ) -> None:
        if not all(math.isfinite(c) for c in (*start_m, *goal_m, t0_s, v0_along_m_s)):
            raise ValueError(f"non-finite trajectory input: {start_m} → {goal_m}, t0 {t0_s}")
        self.start_m = start_m
        self.goal_m = goal_m
        self.t0_s = t0_s
        self.limits = limits
        delta = tuple(g - s for g, s in zip(goal_m, start_m, strict=True))
        self.distance_m = math.sqrt(sum(d * d for d in delta))
        self.direction: Vec3 = (0.0, 0.0, 0.0)
        self.max_speed_m_s = self.v0_m_s = self.cruise_m_s = 0.0
        self._phases: list[_Phase] = []
        if self.distance_m < HOLD_DISTANCE_M:
            return  # a hold: the goal, at rest
        ux, uy, uz = (d / self.distance_m for d in delta)
        self.direction = (ux, uy, uz)
        horizontal = math.hypot(ux, uy)
        # the speed along the segment whose horizontal and vertical parts both keep their limits
        self.max_speed_m_s = min(
            limits.max_speed_h_m_s / horizontal if horizontal > 0 else math.inf,
            limits.max_speed_v_m_s / abs(uz) if uz != 0 else math.inf,
        )
        a = limits.max_accel_m_s2
        d = self.distance_m
        self.v0_m_s = min(max(v0_along_m_s, 0.0), math.sqrt(2.0 * a * d), self.max_speed_m_s)

        def profile(cruise_m_s: float) -> list[_Phase]:
            return _phases(d, self.v0_m_s, cruise_m_s, a)

        cruise = self.max_speed_m_s
        if arrive_by_s is not None and _duration_s(profile(cruise)) < arrive_by_s - t0_s:
            # the lowest cruise speed that still arrives in time (the duration falls as it rises)
            wanted_s = arrive_by_s - t0_s
            lo, hi = _MIN_CRUISE_M_S, cruise
            for _ in range(_BISECT_ITERATIONS):
                mid = 0.5 * (lo + hi)
                if _duration_s(profile(mid)) > wanted_s:
                    lo = mid
                else:
                    hi = mid
            cruise = hi
        self._phases = profile(cruise)
        self.cruise_m_s = cruise

    @property
    def duration_s(self) -> float:
        return _duration_s(self._phases)

    @property
    def arrival_s(self) -> float:
        """The clock time the reference reaches the goal (at rest)."""
        return self.t0_s + self.duration_s

    @property
    def peak_speed_m_s(self) -> float:
        ends = [max(p.v_m_s, p.v_m_s + p.accel_m_s2 * p.duration_s) for p in self._phases]
        return max(ends, default=0.0)

    def _along(self, t_s: float) -> tuple[float, float]:
        """Arc length (m) and speed (m/s) along the segment at clock time `t_s`."""
        tau = t_s - self.t0_s
        if not self._phases or tau >= self.duration_s:
            return self.distance_m, 0.0
        if tau <= 0:
            return 0.0, self.v0_m_s
        for p in self._phases:
            if tau < p.t_s + p.duration_s:
                dt = tau - p.t_s
                s = p.s_m + p.v_m_s * dt + 0.5 * p.accel_m_s2 * dt * dt
                return min(max(s, 0.0), self.distance_m), max(p.v_m_s + p.accel_m_s2 * dt, 0.0)
        return self.distance_m, 0.0

    def sample(self, t_s: float) -> TrajectorySample:
        """Position and velocity of the reference at clock time `t_s`."""
        s, v = self._along(t_s)
        if s >= self.distance_m:  # exactly the goal, not start + distance·direction
            return TrajectorySample(self.goal_m, (0.0, 0.0, 0.0))
        u = self.direction
        position = (
            self.start_m[0] + s * u[0],
            self.start_m[1] + s * u[1],
            self.start_m[2] + s * u[2],
        )
        return TrajectorySample(position, (v * u[0], v * u[1], v * u[2]))


# A hop continues the vehicle's motion when it already moves this fast, within ~45° of the goal.
CONTINUE_MIN_SPEED_M_S = 3.0
CONTINUE_MIN_COS = 0.7


def continues_motion(
    velocity_m_s: Vec3,
    start_m: Vec3,
    goal_m: Vec3,
    *,
    min_speed_m_s: float = CONTINUE_MIN_SPEED_M_S,
    min_cos: float = CONTINUE_MIN_COS,
) -> bool:
    """Whether the hop start → goal continues the vehicle's horizontal motion.

    The controller flies such a hop on a `SegmentTrajectory` (the feed-forward keeps the vehicle
    moving instead of braking at the previous goal) and any other hop as a plain position
    setpoint: a vehicle that must first kill velocity pointing elsewhere does that best on the
    autopilot's own position loop, which a profile along the new segment (starting at rest on
    it) only delays (measured, docs/controller.md)."""
    dx, dy = goal_m[0] - start_m[0], goal_m[1] - start_m[1]
    distance_m = math.hypot(dx, dy)
    speed_m_s = math.hypot(velocity_m_s[0], velocity_m_s[1])
    if distance_m < HOLD_DISTANCE_M or not speed_m_s >= min_speed_m_s:
        return False
    along_m_s = (velocity_m_s[0] * dx + velocity_m_s[1] * dy) / distance_m
    return along_m_s >= min_cos * speed_m_s
