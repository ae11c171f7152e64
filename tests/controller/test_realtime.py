"""Flights at the speeds users run: real time (1×) and 2×, 5× (issue 14.0), and a vehicle that
falls out of its position mode (issue 14.7).

At 1× the climb to 120 m takes longer than the controller's 30 s stall timeout, which is what
aborted every real-time run once. The scenarios launch the vehicles at their initial positions
(no transit), so a run is the climb and the instants; 2× and 5× climb to 30 m only.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from tests.controller.flight_helpers import RUN_TIMEOUT_S, needs_flight_sim, run_args, sim
from uavctl.recording import load_run

pytestmark = [needs_flight_sim, pytest.mark.slow]

HERE = Path(__file__).parent
REALTIME_SCENARIO = HERE / "e2e-realtime.toml"  # 120 m climb: > 30 s at 1×
LOW_SCENARIO = HERE / "e2e-low.toml"  # 30 m climb


def _fly(tmp_path: Path, scenario: Path, speed: float, instants: int, *extra: str, **sim_kw):
    out = tmp_path / "run"
    with sim(tmp_path, scenario=scenario, speed=speed, **sim_kw) as s:
        cmd = run_args(s.urls, out, *extra, instants=instants)
        cmd[cmd.index("--scenario") + 1] = str(scenario)
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    return out, proc


def _check_completed(out: Path, proc: subprocess.CompletedProcess, instants: int) -> None:
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    record = load_run(out)
    assert record.summary is not None and record.summary["completed"] is True
    assert len(record.rows) == instants
    assert [e["launched"] for e in record.events if e["event"] == "take_off"] == [True, True]
    # the vehicle's own clock advanced by about one instant per instant (vehicle time)
    instant_s = record.run["scenario"]["instant_s"]
    for j in range(record.n_uavs):
        own = record.column(f"uav{j}_boot_end_s") - record.column(f"uav{j}_boot_start_s")
        assert all(abs(d - instant_s) < 1.0 for d in own), own


def test_real_time_1x_climb_longer_than_the_stall_timeout(tmp_path: Path) -> None:
    out, proc = _fly(tmp_path, REALTIME_SCENARIO, 1.0, 1)
    _check_completed(out, proc, 1)


@pytest.mark.parametrize("speed", [2.0, 5.0])
def test_low_altitude_at_2x_and_5x(tmp_path: Path, speed: float) -> None:
    out, proc = _fly(tmp_path, LOW_SCENARIO, speed, 2)
    _check_completed(out, proc, 2)


def test_vehicle_in_hold_is_named_within_seconds(tmp_path: Path) -> None:
    """The simulator's offboard timeout (sim s) is shorter than the setpoint gap at this speed:
    the vehicles fall to HOLD right after OFFBOARD. The run ends at once with one line naming
    the vehicle, its mode and its distance, holds the vehicles and says it is incomplete."""
    out, proc = _fly(tmp_path, LOW_SCENARIO, 8.0, 2, extra=("--offboard-timeout-s", "0.1"))
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-2]
    assert "vehicle 0" in last or "vehicle 1" in last, proc.stderr[-2000:]
    assert "mode HOLD (not OFFBOARD)" in last and " m from its goal" in last, last
    record = load_run(out)
    assert record.summary is not None and record.summary["completed"] is False
    assert "HOLD" in record.summary["reason"]
    kinds = [e["event"] for e in record.events]
    assert "not_following" in kinds and kinds.count("hold") == 2
