"""The transit's progress check: a vehicle that has reached its initial position and waits for
the others (minutes at 1x on a large area) is not "not moving"; one that stalls short of its
goal, or drifts off it and stalls, still is. Unit test: the check on stand-in vehicles."""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import pytest

from uavctl.fleet import AT_GOAL_M, NOT_MOVING_S, Fleet, LinkStatus, VehicleStalledError


def _fleet(position: tuple[float, float, float], goal: tuple[float, float, float]):
    v = SimpleNamespace(
        status=LinkStatus.OK,
        goal_xyz_m=goal,
        best_goal_distance_m=math.inf,
        progress_monotonic_s=time.monotonic(),
        label="vehicle 0",
    )
    where = {"xyz": position}
    fleet = SimpleNamespace(
        vehicles=[v],
        reported_xyz=lambda _v: where["xyz"],
        stall_text=lambda _v, what: f"vehicle 0 {what}",
    )
    return fleet, v, where


def _check(fleet) -> None:
    Fleet.check_transit_progress(fleet)  # type: ignore[arg-type]


def test_arrived_vehicle_waiting_is_not_stalled() -> None:
    fleet, v, _ = _fleet((100.0, 100.0, 200.0), (100.0, 101.0, 200.0))
    _check(fleet)
    v.progress_monotonic_s -= NOT_MOVING_S + 1  # as if it had waited there for long
    _check(fleet)  # still at its goal: fine


def test_vehicle_stalled_short_of_or_off_its_goal_is_reported() -> None:
    fleet, v, where = _fleet((0.0, 0.0, 200.0), (500.0, 0.0, 200.0))
    _check(fleet)
    v.progress_monotonic_s -= NOT_MOVING_S + 1
    with pytest.raises(VehicleStalledError, match="has not moved towards its goal"):
        _check(fleet)
    fleet, v, where = _fleet((500.0, 0.0, 200.0), (500.0, 0.0, 200.0))
    _check(fleet)
    where["xyz"] = (500.0 + 3 * AT_GOAL_M, 0.0, 200.0)  # drifted off and stays there
    _check(fleet)
    v.progress_monotonic_s -= NOT_MOVING_S + 1
    with pytest.raises(VehicleStalledError):
        _check(fleet)
