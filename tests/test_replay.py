"""`uavctl replay`: one short real flight (flight_sim + controller, recorded once per module),
replayed from its run directory and from its tlog alone; tampered and truncated copies refused."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from uavctl.cli import main as cli_main
from uavctl.recording import INSTANTS_CSV, RUN_JSON, SCENARIO_COPY, SUMMARY_JSON, TLOG, load_run
from uavctl.replay import ReplayError, check_run, replay_run, track_from_tlog
from uavctl.scenario import load_scenario

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("flight_sim.cli") is None
    or importlib.util.find_spec("jsbsim") is None,
    reason="flight_sim / jsbsim not available",
)

E2E_SCENARIO = Path(__file__).parent / "controller" / "e2e.toml"
INSTANTS = 4
SIM_SPEED = 8.0
TELEMETRY_PERIOD_S = 0.1  # the controller asks LOCAL_POSITION_NED at 10 Hz (vehicle time)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One kmeans flight of 4 instants, vehicles already airborne at 120 m (~10 s wall)."""
    from uavctl.controller import RunConfig, run_controller
    from uavctl.simlaunch import (
        flight_sim_command,
        free_consecutive_udp_ports,
        launch_homes,
        running_flight_sim,
    )

    out = tmp_path_factory.mktemp("replay") / "run"
    homes = launch_homes(E2E_SCENARIO)
    base = free_consecutive_udp_ports(len(homes))
    cmd = flight_sim_command(homes, base, speed=SIM_SPEED, airborne_alt_m=120.0)
    with running_flight_sim(cmd, out.parent / "flight_sim.err"):
        result = run_controller(
            RunConfig(
                scenario_path=E2E_SCENARIO,
                planner_spec="kmeans",
                vehicles=[f"udpin:127.0.0.1:{base + k}" for k in range(len(homes))],
                out_dir=out,
                instants=INSTANTS,
                live=False,
            )
        )
    assert result.summary["completed"]
    return out


def _copy(run_dir: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "copy"
    shutil.copytree(run_dir, dst)
    return dst


def test_replay_reproduces_the_recorded_sum_rates(run_dir: Path, tmp_path: Path, capsys) -> None:
    result = replay_run(run_dir)
    record = load_run(run_dir)
    assert result.differences == []
    flown = result.evaluation.traces[0]
    assert flown.label == "flown:kmeans"
    np.testing.assert_array_equal(flown.sum_rate_bps, record.column("sum_rate_bps"))  # bit-exact

    out = tmp_path / "out"
    rc = cli_main(
        [
            *("replay", str(run_dir), "--planner", "kmeans", "--planner", "fixed"),
            *("--out", str(out), "--no-progress"),
        ]
    )
    assert rc == 0
    assert "reproduced: all 4 recorded sum rates" in capsys.readouterr().out
    for name in (
        "sum_rate.csv",
        "summary.json",
        "sum_rate.png",
        "snapshot.png",
        "table.md",
        "tracks_density.png",
        "tracking_error.png",
    ):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["replay"]["reproduced"] is True
    assert list(summary["planners"]) == ["flown:kmeans", "kmeans", "fixed"]
    assert summary["planners"]["flown:kmeans"]["decision_ms_median"] is None  # not recorded
    header = (out / "sum_rate.csv").read_text().splitlines()[0]
    assert header == "instant,flown:kmeans_bps,kmeans_bps,fixed_bps"


def test_an_edited_csv_value_is_reported(run_dir: Path, tmp_path: Path, capsys) -> None:
    run = _copy(run_dir, tmp_path)
    lines = (run / INSTANTS_CSV).read_text().splitlines()
    header = lines[0].split(",")
    col = header.index("uav0_x_m")
    row = lines[3].split(",")  # instant 2
    row[col] = repr(float(row[col]) + 40.0)
    lines[3] = ",".join(row)
    (run / INSTANTS_CSV).write_text("\n".join(lines) + "\n")
    rc = cli_main(["replay", str(run), "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 3
    assert "NOT reproduced" in err and "instant 2: sum_rate_bps recorded" in err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["replay"]["reproduced"] is False
    assert {d["instant"] for d in summary["replay"]["differences"]} == {2}


def test_a_changed_scenario_file_is_refused(run_dir: Path, tmp_path: Path, capsys) -> None:
    run = _copy(run_dir, tmp_path)
    text = (run / SCENARIO_COPY).read_text()
    (run / SCENARIO_COPY).write_text(text.replace("count = 60", "count = 61"))
    rc = cli_main(["replay", str(run), "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "refused" in err and "scenario.toml: sha256" in err
    # without the file hash in run.json, the content hash catches it
    meta = json.loads((run / RUN_JSON).read_text())
    del meta["scenario"]["file_sha256"]
    (run / RUN_JSON).write_text(json.dumps(meta))
    with pytest.raises(ReplayError, match=r"content hash .* scenario.content_hash"):
        check_run(run)


def test_incomplete_truncated_and_foreign_runs_are_refused(run_dir: Path, tmp_path: Path) -> None:
    run = _copy(run_dir, tmp_path)
    lines = (run / INSTANTS_CSV).read_text().splitlines()
    (run / INSTANTS_CSV).write_text("\n".join(lines[:-1]) + "\n")  # last instant gone
    with pytest.raises(ReplayError, match=r"3 complete rows, but summary.json says .* = 4"):
        check_run(run)
    (run / INSTANTS_CSV).write_text(lines[0] + "\n")
    (run / SUMMARY_JSON).unlink()  # a run killed before its first instant
    with pytest.raises(ReplayError, match=r"instants\.csv: no completed instants"):
        check_run(run)
    (run / INSTANTS_CSV).unlink()
    with pytest.raises(ReplayError, match=r"incomplete run directory, missing instants\.csv"):
        check_run(run)

    run2 = tmp_path / "v2"
    shutil.copytree(run_dir, run2)
    meta = json.loads((run2 / RUN_JSON).read_text())
    meta["format_version"] = 99
    (run2 / RUN_JSON).write_text(json.dumps(meta))
    readable = "format_version = 99; this uavctl reads versions 1, 2, 3"
    with pytest.raises(ReplayError, match=readable):
        check_run(run2)


def _instant0_start_s(run_dir: Path) -> float:
    """Vehicle time (s) at which the controller started instant 0, from the tlog alone plus the
    instant-0 *command* (not a position): the first setpoint to vehicle 1 equal to it."""
    from pymavlink import mavutil

    from uavctl.mavlink import HomePosition, ScenarioFrame

    record = load_run(run_dir)
    s = load_scenario(run_dir / SCENARIO_COPY)
    frame = ScenarioFrame(s.origin.latitude_deg, s.origin.longitude_deg, s.origin.altitude_m)
    cmd0 = record.positions("cmd")[0, 0]
    conn = mavutil.mavlink_connection(str(run_dir / TLOG))
    vehicle_frame, ref_ms = None, None
    types = ["HOME_POSITION", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"]
    while (m := conn.recv_match(type=types)) is not None:
        if m.get_type() == "HOME_POSITION" and m.get_srcSystem() == 1:
            home = HomePosition(
                m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3, m.x, m.y, m.z
            )
            vehicle_frame = frame.vehicle_frame(home)
        elif m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 1:
            ref_ms = m.time_boot_ms
        elif m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and m.target_system == 1:
            target = vehicle_frame.xyz_to_ned(*cmd0) if vehicle_frame else None
            if target is not None and np.allclose([m.x, m.y, m.z], target, atol=0.01):
                return ref_ms / 1000.0
    raise AssertionError("instant-0 setpoint not in the tlog")


def test_the_tlog_aligns_itself_at_the_first_setpoints_of_instant_0(run_dir: Path) -> None:
    """Issue 14.4: without --start-s, instant 0 is found from the setpoint stream in the log
    (not "once every vehicle has a position"), on the vehicle's own clock, which the run also
    records per instant (uavN_boot_start_s)."""
    from uavctl.replay import replay_tlog

    record = load_run(run_dir)
    scenario = load_scenario(run_dir / SCENARIO_COPY)
    track = track_from_tlog(run_dir / TLOG, scenario, INSTANTS)
    assert track.alignment.startswith("setpoints"), track.alignment
    assert abs(track.start_s - _instant0_start_s(run_dir)) <= 2 * TELEMETRY_PERIOD_S * SIM_SPEED
    own_start_s = float(record.rows[0]["uav0_boot_start_s"])
    assert abs(track.start_s - own_start_s) <= 2 * TELEMETRY_PERIOD_S * SIM_SPEED
    result = replay_tlog(run_dir / TLOG, scenario, instants=INSTANTS)
    flown = result.evaluation.traces[0].mean_sum_rate_bps
    recorded = float(np.mean(record.column("sum_rate_bps")))
    assert abs(flown - recorded) / recorded < 0.01, (flown, recorded)


def test_the_tlog_alone_gives_the_tables_positions(run_dir: Path, tmp_path: Path) -> None:
    record = load_run(run_dir)
    scenario = load_scenario(run_dir / SCENARIO_COPY)
    start_s = _instant0_start_s(run_dir)
    # Tolerance: both sample the same 10 Hz stream, but the controller reads it on a 20 ms wall
    # tick (160 ms vehicle time at 8×), so its "end of instant" is late by up to the lateness in
    # its own table, and the tlog's t0 comes from the first setpoint (±1 telemetry period).
    # A vehicle moves at most speed_m_s in a second of vehicle time.
    nominal_end_s = record.column("vehicle_time_start_s") + scenario.instant_s
    lateness_s = float(np.max(np.abs(record.column("vehicle_time_end_s") - nominal_end_s)))
    tolerance_m = scenario.uav_speed_m_s * (lateness_s + 2 * TELEMETRY_PERIOD_S) + 0.05
    table = record.positions()
    for source, extra_m in (("local", 0.0), ("global", 0.05)):  # 1e-7° ≈ 1.1 cm, alt in mm
        track = track_from_tlog(run_dir / TLOG, scenario, INSTANTS, start_s, source=source)
        assert track.source == source and track.sysids == [1, 2]
        error_m = np.linalg.norm(track.xyz_m - table, axis=2)
        assert np.all(error_m <= tolerance_m + extra_m), (error_m, tolerance_m)
        start_error_m = np.linalg.norm(track.start_xyz_m - record.positions("start")[0], axis=1)
        assert np.all(start_error_m <= tolerance_m + extra_m), start_error_m

    out = tmp_path / "out"
    rc = cli_main(
        [
            *("replay", "--tlog", str(run_dir / TLOG), "--scenario", str(run_dir / SCENARIO_COPY)),
            *("--start-s", f"{start_s}", "--instants", str(INSTANTS), "--planner", "fixed"),
            *("--out", str(out), "--no-progress"),
        ]
    )
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["planners"]) == ["tlog", "fixed"] and summary["instants"] == INSTANTS
    assert (out / "tracks_density.png").exists() and not (out / "tracking_error.png").exists()
    with pytest.raises(ReplayError, match="the log covers"):
        track_from_tlog(run_dir / TLOG, scenario, 1000, start_s)


@pytest.mark.skipif(
    importlib.util.find_spec("MAVProxy") is None,
    reason="MAVProxy is not installed (pip install MAVProxy; it is in the test extra)",
)
def test_a_mavproxy_tlog_of_a_run_replays_within_1_percent(tmp_path: Path) -> None:
    """Issue 14.4: MAVProxy routes the controller's traffic to both vehicles and writes its own
    tlog; `replay --tlog` finds instant 0 in it without --start-s (on the vehicle's clock, the
    same time the run records as uav0_boot_start_s) and scores the flight within 1 % of the
    run."""
    import os
    import signal
    import subprocess
    import sys

    from tests.controller.flight_helpers import run_args
    from uavctl.simlaunch import (
        flight_sim_command,
        free_consecutive_udp_ports,
        launch_homes,
        running_flight_sim,
        stop_process,
    )

    homes = launch_homes(E2E_SCENARIO)
    base = free_consecutive_udp_ports(len(homes))
    gcs_port = free_consecutive_udp_ports(1)
    tlog = tmp_path / "mavproxy.tlog"
    out = tmp_path / "run"
    sim_cmd = flight_sim_command(homes, base, speed=4.0, airborne_alt_m=120.0)
    with running_flight_sim(sim_cmd, tmp_path / "flight_sim.err"):
        masters = [f"--master=udpin:127.0.0.1:{base + k}" for k in range(len(homes))]
        proxy = subprocess.Popen(
            [
                *(sys.executable, "-m", "MAVProxy.mavproxy", *masters),
                *(f"--out=udpout:127.0.0.1:{gcs_port}", f"--logfile={tlog}", "--non-interactive"),
                *("--daemon", f"--state-basedir={tmp_path}"),
            ],
            stdout=open(tmp_path / "mavproxy.out", "w"),  # noqa: SIM115 (child owns it)
            stderr=subprocess.STDOUT,
            cwd=tmp_path,
            env=dict(os.environ, TERM="dumb"),
        )
        try:
            urls = [f"udpin:127.0.0.1:{gcs_port}#{k + 1}" for k in range(len(homes))]
            run = subprocess.run(
                run_args(urls, out, instants=INSTANTS), capture_output=True, text=True, timeout=240
            )
        finally:
            proxy.send_signal(signal.SIGINT)  # MAVProxy flushes its log on the way out
            try:
                proxy.wait(timeout=15)
            except subprocess.TimeoutExpired:
                stop_process(proxy)  # type: ignore[arg-type]
    assert run.returncode == 0, run.stderr[-3000:]
    record = load_run(out)
    scenario = load_scenario(out / SCENARIO_COPY)
    rc = cli_main(
        [
            *("replay", "--tlog", str(tlog), "--scenario", str(out / SCENARIO_COPY)),
            *("--instants", str(INSTANTS), "--out", str(tmp_path / "replay"), "--no-progress"),
        ]
    )
    assert rc == 0
    summary = json.loads((tmp_path / "replay" / "summary.json").read_text())
    flown = summary["planners"]["tlog"]["mean_sum_rate_bps"]
    recorded = float(np.mean(record.column("sum_rate_bps")))
    track = track_from_tlog(tlog, scenario, INSTANTS)
    own_start_s = float(record.rows[0]["uav0_boot_start_s"])
    print(
        f"MAVProxy tlog: instant 0 at vehicle time {track.start_s:.3f} s ({track.alignment}), "
        f"run recorded {own_start_s:.3f} s; mean sum rate {flown / 1e6:.3f} vs "
        f"{recorded / 1e6:.3f} Mbit/s recorded ({flown / recorded - 1:+.4%})"
    )
    assert abs(flown - recorded) / recorded < 0.01
    assert abs(track.start_s - own_start_s) <= 0.5
