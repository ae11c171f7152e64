"""uavctl.trajectory: the position + velocity profile of one instant's hop, checked by sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavctl.trajectory import MotionLimits, SegmentTrajectory, continues_motion

LIMITS = MotionLimits(max_speed_h_m_s=10.0, max_accel_m_s2=5.0, max_speed_v_m_s=2.0)
DT_S = 0.002


def samples(tr: SegmentTrajectory, t_end_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    times = np.arange(tr.t0_s - 0.5, t_end_s, DT_S)
    pos = np.array([tr.sample(t).position_m for t in times])
    vel = np.array([tr.sample(t).velocity_m_s for t in times])
    return times, pos, vel


CASES = [
    # start, goal, v0 along, arrive within (s) or None
    ((0.0, 0.0, 200.0), (50.0, 0.0, 200.0), 0.0, 5.0),  # full step from rest: cannot make it
    ((0.0, 0.0, 200.0), (30.0, 40.0, 200.0), 9.0, 5.0),  # moving on, diagonal
    ((10.0, -5.0, 200.0), (12.0, -9.0, 201.0), 0.0, 5.0),  # short, with a climb: stretched
    ((0.0, 0.0, 200.0), (0.0, 50.0, 199.0), 14.0, None),  # too fast: brakes, fastest profile
    ((0.0, 0.0, 200.0), (3.0, 0.0, 200.0), 9.0, 5.0),  # fast vehicle, short hop
    ((0.0, 0.0, 100.0), (0.0, 0.0, 110.0), 0.0, 5.0),  # vertical only
]


@pytest.mark.parametrize(("start", "goal", "v0", "within_s"), CASES)
def test_profile_keeps_the_limits_stays_on_the_segment_and_ends_at_the_goal(
    start: tuple[float, float, float],
    goal: tuple[float, float, float],
    v0: float,
    within_s: float | None,
) -> None:
    t0 = 100.0
    arrive_by = None if within_s is None else t0 + within_s
    tr = SegmentTrajectory(
        start, goal, t0_s=t0, limits=LIMITS, arrive_by_s=arrive_by, v0_along_m_s=v0
    )
    times, pos, vel = samples(tr, tr.arrival_s + 1.0)
    # speed limits, horizontal and vertical (small slack: float sums)
    assert np.hypot(vel[:, 0], vel[:, 1]).max() <= LIMITS.max_speed_h_m_s + 1e-9
    assert np.abs(vel[:, 2]).max() <= LIMITS.max_speed_v_m_s + 1e-9
    # acceleration (finite differences of the sampled velocity), away from the jump at t0 when
    # the vehicle already moves (v0 is its own speed, not a step the profile asks for)
    moving = times > t0 + 2 * DT_S
    acc = np.linalg.norm(np.diff(vel[moving], axis=0), axis=1) / DT_S
    assert acc.max() <= LIMITS.max_accel_m_s2 * (1 + 1e-6) + 1e-6
    # the sampled velocity is the derivative of the sampled position
    fd = np.diff(pos, axis=0) / DT_S
    mid = 0.5 * (vel[1:] + vel[:-1])
    assert np.abs(fd - mid)[moving[1:]].max() < LIMITS.max_accel_m_s2 * DT_S  # kinks: a·dt/4
    # on the segment: distance from the start along the direction in [0, |goal - start|] and no
    # distance off the line
    s, g = np.array(start), np.array(goal)
    length = np.linalg.norm(g - s)
    u = (g - s) / length
    along = (pos - s) @ u
    off = np.linalg.norm((pos - s) - along[:, None] * u, axis=1)
    assert along.min() >= -1e-9 and along.max() <= length + 1e-9
    assert off.max() < 1e-9
    # ends exactly at the goal, at rest, and stays there
    end = times >= tr.arrival_s
    assert np.all(pos[end] == g) and np.all(vel[end] == 0.0)
    assert tr.sample(tr.arrival_s + 100.0).position_m == goal
    # in time when the limits allow it; else the fastest (rest-to-rest at the limits)
    if arrive_by is not None:
        fastest = SegmentTrajectory(start, goal, t0_s=t0, limits=LIMITS, v0_along_m_s=v0)
        assert tr.arrival_s <= max(arrive_by, fastest.arrival_s) + 1e-6
        assert tr.arrival_s >= fastest.arrival_s - 1e-6


def test_full_step_from_rest_takes_longer_than_an_instant() -> None:
    """The physics of docs/controller.md: 50 m rest-to-rest at 5 m/s² needs 2·√(50/5) = 6.32 s
    (peak 15.8 m/s) without a speed limit, 7 s at 10 m/s; a vehicle already at 10 m/s 6 s."""
    fast = MotionLimits(max_speed_h_m_s=100.0, max_accel_m_s2=5.0)
    bang = SegmentTrajectory((0, 0, 0), (50, 0, 0), t0_s=0.0, limits=fast)
    assert bang.duration_s == pytest.approx(2 * math.sqrt(10.0))
    assert bang.peak_speed_m_s == pytest.approx(math.sqrt(250.0))
    at10 = SegmentTrajectory((0, 0, 0), (50, 0, 0), t0_s=0.0, limits=LIMITS)
    assert at10.duration_s == pytest.approx(2.0 + 3.0 + 2.0)  # accelerate, cruise 30 m, brake
    moving = SegmentTrajectory((0, 0, 0), (50, 0, 0), t0_s=0.0, limits=LIMITS, v0_along_m_s=10.0)
    assert moving.duration_s == pytest.approx(4.0 + 2.0)  # cruise 40 m, brake 10 m
    assert moving.sample(0.0).velocity_m_s == pytest.approx((10.0, 0.0, 0.0))


def test_short_hop_is_stretched_to_arrive_by_the_deadline() -> None:
    tr = SegmentTrajectory((0, 0, 0), (20, 0, 0), t0_s=0.0, limits=LIMITS, arrive_by_s=5.0)
    assert tr.arrival_s == pytest.approx(5.0, abs=1e-6)
    assert tr.peak_speed_m_s < LIMITS.max_speed_h_m_s  # slower than it could: gentler
    fastest = SegmentTrajectory((0, 0, 0), (20, 0, 0), t0_s=0.0, limits=LIMITS)
    assert fastest.arrival_s < 4.5


def test_zero_move_is_a_hold_and_before_the_start_is_the_start() -> None:
    goal = (5.0, 6.0, 7.0)
    hold = SegmentTrajectory(goal, goal, t0_s=3.0, limits=LIMITS, v0_along_m_s=8.0)
    for t in (0.0, 3.0, 3.5, 100.0):
        at = hold.sample(t)
        assert at.position_m == goal and at.velocity_m_s == (0.0, 0.0, 0.0)
    assert hold.duration_s == 0.0
    tr = SegmentTrajectory((0, 0, 0), (10, 0, 0), t0_s=3.0, limits=LIMITS)
    assert tr.sample(1.0).position_m == (0.0, 0.0, 0.0)


def test_moving_away_is_clamped_to_start_at_rest_and_bad_input_is_refused() -> None:
    away = SegmentTrajectory((0, 0, 0), (10, 0, 0), t0_s=0.0, limits=LIMITS, v0_along_m_s=-6.0)
    assert away.v0_m_s == 0.0
    with pytest.raises(ValueError, match="non-finite"):
        SegmentTrajectory((0, 0, math.nan), (1, 0, 0), t0_s=0.0, limits=LIMITS)
    with pytest.raises(ValueError, match="> 0"):
        MotionLimits(max_speed_h_m_s=10.0, max_accel_m_s2=0.0)


@pytest.mark.parametrize(
    ("velocity", "goal", "expected"),
    [
        ((9.0, 0.0, 0.0), (50.0, 0.0, 0.0), True),  # straight on
        ((7.0, 5.0, 0.0), (50.0, 0.0, 0.0), True),  # within 45°
        ((0.0, 9.0, 0.0), (50.0, 0.0, 0.0), False),  # a turn
        ((-9.0, 0.0, 0.0), (50.0, 0.0, 0.0), False),  # a reversal
        ((1.0, 0.0, 0.0), (50.0, 0.0, 0.0), False),  # (nearly) at rest
        ((9.0, 0.0, 0.0), (0.0, 0.0, 0.0), False),  # a hold
        ((math.nan, math.nan, math.nan), (50.0, 0.0, 0.0), False),  # no telemetry yet
    ],
)
def test_continues_motion(
    velocity: tuple[float, float, float], goal: tuple[float, float, float], expected: bool
) -> None:
    assert continues_motion(velocity, (0.0, 0.0, 0.0), goal) is expected


def test_tlog_counts_a_trajectory_once_not_every_sample() -> None:
    """`replay --tlog` finds instants from setpoint changes: the samples of one trajectory
    (velocity feed-forward, every 50 ms) are one change, a step setpoint is one too."""
    from dataclasses import dataclass

    from uavctl.mavlink.commands import POSITION_ONLY_MASK, POSITION_VELOCITY_MASK
    from uavctl.tlog_track import setpoint_change_times_ms

    @dataclass
    class Msg:
        kind: str
        src: int = 1
        time_boot_ms: int = 0
        target_system: int = 1
        x: float = 0.0
        y: float = 0.0
        z: float = -200.0
        type_mask: int = POSITION_ONLY_MASK

        def get_type(self) -> str:
            return self.kind

        def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's name
            return self.src

    msgs: list[Msg] = []
    for k in range(200):  # 10 s at 20 Hz: a step hop, then a 50 m trajectory
        ms = 50 * k
        msgs.append(Msg("LOCAL_POSITION_NED", time_boot_ms=ms))
        if k < 100:
            msgs.append(Msg("SET_POSITION_TARGET_LOCAL_NED", x=50.0))
        else:
            x = 50.0 + min(50.0, 0.5 * (k - 100))
            msgs.append(Msg("SET_POSITION_TARGET_LOCAL_NED", x=x, type_mask=POSITION_VELOCITY_MASK))
    assert setpoint_change_times_ms(msgs, [1]) == [0.0, 5000.0]
