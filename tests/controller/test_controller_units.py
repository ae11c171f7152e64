"""Pure parts of the controller and the run directory, without vehicles."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.controller.flight_helpers import E2E_SCENARIO
from uavctl.controller import VehicleClock
from uavctl.mavlink import HomePosition, ScenarioFrame, clamp_setpoint
from uavctl.mavlink.safety import AreaBox
from uavctl.recording import INSTANTS_CSV, RunRecorder, csv_columns, load_run, row_dict
from uavctl.scenario import load_scenario
from uavctl.simlaunch import launch_homes


def test_launch_homes_map_back_to_launch_points() -> None:
    scenario = load_scenario("scenarios/paper.toml")
    o = scenario.origin
    frame = ScenarioFrame(o.latitude_deg, o.longitude_deg, o.altitude_m)
    for (lat, lon, alt), xy in zip(
        launch_homes("scenarios/paper.toml"), scenario.launch_xy_m, strict=True
    ):
        x, y, z = frame.vehicle_frame(HomePosition(lat, lon, alt)).origin_xyz_m
        # flight_sim gets homes printed with 9 decimals (≈ 0.1 mm)
        assert abs(x - xy[0]) < 1e-3 and abs(y - xy[1]) < 1e-3 and abs(z) < 1e-3


def test_vehicle_clock_survives_restart_and_reference_switch() -> None:
    clock = VehicleClock()
    assert clock.update([1000, 1000], [True, True]) == 0
    assert clock.update([1500, 1500], [True, True]) == 500
    assert clock.update([20, 1600], [True, True]) == 500  # vehicle 0 restarted: no step
    assert clock.update([120, 1700], [True, True]) == 600
    # vehicle 0 lost: vehicle 1 takes over at once, credited with its step since the last one
    assert clock.update([120, 1800], [False, True]) == 700
    assert clock.update([120, 1900], [False, True]) == 800
    assert clock.reference == 1
    assert clock.update([220, 2000], [True, True]) == 900  # vehicle 0 back: rejoins, no jump
    assert clock.update([5000, 2100], [True, True]) == 1000  # and does not drive the clock


def test_vehicle_clock_goes_on_when_vehicle_0_falls_silent(monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 14.5: vehicle 0 was the clock reference; while it was silent (not yet marked
    lost, 3 s), the instant did not advance although vehicle 1 reported fine."""
    import uavctl.fleet as fleet

    now = [100.0]
    monkeypatch.setattr(fleet.time, "monotonic", lambda: now[0])
    clock = VehicleClock()
    assert clock.update([1000, 5000], [True, True]) == 0
    now[0] += 0.1
    assert clock.update([1100, 5100], [True, True]) == 100
    now[0] += 0.1  # vehicle 0's last report repeats (it is silent), still counted alive
    assert clock.update([1100, 5200], [True, True]) == 100  # not yet: one late report is normal
    now[0] += 0.5  # silent for more than SWITCH_AFTER_S of wall time: vehicle 1 takes over
    assert clock.update([1100, 5300], [True, True]) == 300  # with the time vehicle 0 missed
    now[0] += 0.1
    assert clock.update([1100, 5400], [True, True]) == 400
    assert clock.reference == 1


def test_vehicle_clock_now_extrapolates_at_the_measured_sim_speed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """`now_s` (trajectory sampling, 20 Hz wall) between the 10 Hz vehicle-time updates: at a
    4× simulator a vehicle step of 100 ms arrives every 25 ms of wall time."""
    import uavctl.fleet as fleet

    now = [50.0]
    monkeypatch.setattr(fleet.time, "monotonic", lambda: now[0])
    clock = VehicleClock()
    clock.update([0], [True])
    for k in range(1, 41):  # 1 s of wall time at 4×
        now[0] += 0.025
        clock.update([100 * k], [True])
    assert clock.now_s() == pytest.approx(4.0)
    now[0] += 0.0125  # half-way to the next update
    assert clock.now_s() == pytest.approx(4.05)
    now[0] += 10.0  # the vehicles stopped answering: capped, not run away
    assert clock.now_s() == pytest.approx(4.0 + VehicleClock.MAX_EXTRAPOLATION_S)


def test_run_command_repeats_the_controller_defaults() -> None:
    """uavctl/commands/run.py repeats the controller's defaults (its --help imports no
    controller); they must stay the same."""
    import uavctl.commands.run as run_command
    import uavctl.controller as controller

    assert run_command.SETPOINT_MODES == controller.SETPOINT_MODES
    assert run_command.TRAJECTORY_LEAD_S == controller.TRAJECTORY_LEAD_S
    assert run_command.SETPOINT_RATE_HZ == controller.DEFAULT_SETPOINT_RATE_HZ
    assert run_command.SETPOINT_MODES[0] == controller.RunConfig.setpoints  # the default


def test_vehicle_clock_stall_timer_starts_when_ticking_starts(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Issue 14.0: the stall timer ran from the clock's creation, so the first tick after a
    climb longer than the stall timeout aborted the run."""
    import uavctl.fleet as fleet

    now = [1000.0]
    monkeypatch.setattr(fleet.time, "monotonic", lambda: now[0])
    clock = VehicleClock()
    now[0] += 70.0  # a 70 s climb at real time, nobody ticking the clock
    clock.start_stall_timer()
    clock.update([65_000, 65_000], [True, True])
    assert clock.stalled_s() == 0.0
    now[0] += 0.1
    assert clock.update([65_100, 65_100], [True, True]) == 100
    assert clock.stalled_s() == 0.0
    now[0] += 31.0  # now the vehicles really are silent
    clock.update([65_100, 65_100], [True, True])
    assert clock.stalled_s() == pytest.approx(31.0)


def test_step_clamp_as_the_controller_uses_it() -> None:
    area = AreaBox(0.0, 1500.0, 0.0, 1500.0)
    sp = clamp_setpoint(
        (2000.0, 700.0, 120.0),
        (1400.0, 700.0, 120.0),
        area=area,
        height_band_m=(100.0, 150.0),
        max_step_m=75.0,
    )
    assert sp.clamped_to_area and sp.step_limited
    assert sp.xyz_m == pytest.approx((1475.0, 700.0, 120.0))


def test_recorder_rows_readable_before_close_and_with_a_torn_line(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path, n_uavs=2, n_bs=3)
    rec.write_metadata({"n_uavs": 2}, E2E_SCENARIO, None)
    cols = csv_columns(2, 3)
    for t in range(3):
        rec.write_instant(row_dict(cols, {"instant": t, "sum_rate_bps": 1.0 + t}), np.zeros((4, 2)))
    # not closed: a killed process leaves exactly this on disk
    record = load_run(tmp_path)
    assert list(record.instants) == [0, 1, 2]
    assert record.ue_xy_m is not None and record.ue_xy_m.shape == (3, 4, 2)
    assert record.summary is None
    with open(tmp_path / INSTANTS_CSV, "a") as fh:
        fh.write("3,0.5,")  # half a row
    assert len(load_run(tmp_path).rows) == 3
    rec.close()


def test_missing_vehicle_is_named(tmp_path: Path) -> None:
    from tests.ports import free_udp_port

    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    cmd = [sys.executable, "-m", "uavctl", "run", "--scenario", str(E2E_SCENARIO)]
    cmd += ["--vehicle", url, "--vehicle", url + "#7", "--out", str(tmp_path / "run")]
    cmd += ["--heartbeat-timeout-s", "1", "--no-live"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert f"no HEARTBEAT from vehicle at {url}" in proc.stderr
    assert "system id 7" in proc.stderr
    assert load_run(tmp_path / "run").summary["interrupted"] is True


def test_ue_positions_append_in_constant_time_and_survive_a_torn_write(tmp_path: Path) -> None:
    from uavctl.recording import AppendableNpy

    rows = [np.random.default_rng(k).uniform(0, 5000, (7, 2)) for k in range(12)]
    writer = AppendableNpy(tmp_path / "ue.npy", (7, 2))
    sizes = []
    for r in rows:
        writer.append(r)
        sizes.append((tmp_path / "ue.npy").stat().st_size)
    assert np.array_equal(np.load(tmp_path / "ue.npy"), np.stack(rows))
    assert len(set(np.diff(sizes))) == 1  # each instant adds exactly one row of bytes
    # a writer killed after the data but before the header update: the file still loads
    with open(tmp_path / "ue.npy", "ab") as fh:
        fh.write(np.zeros((7, 2)).tobytes()[:40])
    assert np.array_equal(np.load(tmp_path / "ue.npy"), np.stack(rows))
    writer.close()


def test_sigterm_inside_an_instant_write_waits_for_the_write() -> None:
    """A SIGTERM that lands while an instant is being written stops the run after the row, its
    UE positions and the completed count are all written (the full suite once saw 1 row with
    instants_completed = 0)."""
    import signal

    from uavctl.controller import StopRequested, _SigtermGuard

    guard = _SigtermGuard()
    written = []
    with pytest.raises(StopRequested), guard.atomic():
        written.append("row")
        guard.handler(signal.SIGTERM, None)  # arrives mid-write: held
        written.append("count")
    assert written == ["row", "count"]
    with pytest.raises(StopRequested):
        guard.handler(signal.SIGTERM, None)  # outside a write: at once
