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
    """Issue 14.7: a vehicle switched to HOLD in the middle of its climb (a failsafe, or another
    GCS: here a second MAVLink sender on the vehicle's own port) is named within seconds, with
    its mode and its distance; the run ends at once (not after the 180 s take-off timeout), the
    vehicles hold and the run directory says it is incomplete."""
    import time

    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from uavctl.simlaunch import free_consecutive_udp_ports

    out = tmp_path / "run"
    bind = free_consecutive_udp_ports(2)  # where the vehicles listen
    # e2e.toml: a 120 m climb, seconds long at 4×, so the switch lands in the climb
    with sim(tmp_path, speed=4.0, extra=("--bind-port", str(bind))) as s:
        proc = subprocess.Popen(
            run_args(s.urls, out, instants=2), stderr=subprocess.PIPE, text=True
        )
        try:
            events = out / "events.jsonl"
            deadline = time.monotonic() + RUN_TIMEOUT_S
            while time.monotonic() < deadline and proc.poll() is None:
                if events.exists() and events.read_text().count('"take_off"') == 2:
                    break
                time.sleep(0.05)
            other_gcs = mavutil.mavlink_connection(
                f"udpout:127.0.0.1:{bind}", source_system=200, dialect="ardupilotmega"
            )
            px4_auto, px4_loiter = 4.0, 3.0  # PX4 HOLD = AUTO.LOITER (main, sub mode)
            for _ in range(3):  # UDP: a few times
                other_gcs.mav.command_long_send(
                    1, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0,
                    mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4_auto, px4_loiter,
                    0, 0, 0, 0,
                )  # fmt: skip
                time.sleep(0.1)
            started = time.monotonic()
            _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
            ended_after_s = time.monotonic() - started
            other_gcs.close()
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 1, err[-3000:]
    assert "Traceback" not in err
    assert ended_after_s < 60.0  # seconds, not the 180 s take-off timeout
    line = err.strip().splitlines()[-2]
    assert line.startswith("uavctl run: aborted: vehicle 0 (udpin:"), line
    assert "stopped its take-off: mode HOLD (not OFFBOARD)" in line, line
    assert " m from its goal" in line, line
    record = load_run(out)
    assert record.summary is not None and record.summary["completed"] is False
    assert "HOLD" in record.summary["reason"]
    kinds = [e["event"] for e in record.events]
    assert "not_following" in kinds and kinds.count("hold") == 2
