"""End to end: `uavctl run` against real JSBSim vehicles (`python -m flight_sim`) over loopback UDP.

Each test starts its own simulator on free ports; instants are timed in vehicle time, so the
modest speed factor only shortens the wall time.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.controller.flight_helpers import (
    E2E_SCENARIO,
    RUN_TIMEOUT_S,
    needs_flight_sim,
    run_args,
    sim,
)
from uavctl.evaluation import score_positions
from uavctl.netmodel import fading_gains
from uavctl.netmodel.reward import sequential_rewards
from uavctl.recording import (
    EVENTS_JSONL,
    INSTANTS_CSV,
    RUN_JSON,
    SCENARIO_COPY,
    SUMMARY_JSON,
    TLOG,
    UE_NPY,
    RunRecord,
    load_run,
    sha256_file,
)
from uavctl.scenario import load_scenario

pytestmark = [needs_flight_sim, pytest.mark.slow]

MIN_SETPOINT_RATE_HZ = 10.0
# End-of-instant distance between reported and commanded position. A step is 50 m in 5 s at a
# 10 m/s speed limit, so the vehicle arrives just about at the end of the instant.
TRACKING_TOLERANCE_M = 15.0
# The first instant starts from a hover at the initial position, so the acceleration from rest
# costs part of a full 50 m step; later instants start moving. 16.5 m and 15.9 m were seen at
# instant 0 (never after it), so instant 0 gets a looser bound.
FIRST_INSTANT_TOLERANCE_M = 20.0


def check_network_model(record: RunRecord) -> None:
    """Recorded sum rates and rewards = the network model on the recorded reported positions."""
    scenario = load_scenario(record.path / SCENARIO_COPY)
    network = scenario.network()
    ue_meta = record.run["ue"]
    regenerated = scenario.ue_trajectory(ue_meta["horizon_instants"], ue_meta["walk_seed"])
    assert record.ue_xy_m is not None
    n_done = len(record.rows)
    np.testing.assert_array_equal(record.ue_xy_m, regenerated[:n_done])
    reported, start = record.positions(), record.positions("start")
    rates, rewards = (
        record.column("sum_rate_bps"),
        np.stack([record.column(f"uav{j}_reward") for j in range(record.n_uavs)], axis=1),
    )
    fading = record.run["fading"]
    for i, t in enumerate(record.instants):
        ue = regenerated[t]
        expected, serving = score_positions(
            network, ue, reported[i], int(t), fading["seed"], fading["model"]
        )
        assert rates[i] == pytest.approx(expected, rel=1e-12)
        per_bs = np.bincount(serving, minlength=record.run["n_bs"])
        assert [int(record.rows[i][f"bs{k}_ues"]) for k in range(len(per_bs))] == list(per_bs)
        h = fading_gains(fading["seed"], int(t), len(ue), record.run["n_bs"], fading["model"])
        expected_rewards, _ = sequential_rewards(network, ue, start[i], reported[i], h)
        np.testing.assert_allclose(rewards[i], expected_rewards)
        if i > 0:  # the next instant starts where the previous one was scored
            np.testing.assert_allclose(start[i], reported[i - 1], atol=5.0)


def check_tracking(record: RunRecord, *, all_links_ok: bool = True) -> None:
    """Tracking and setpoint rate on the instants a vehicle's link was ok; by default (a normal
    flight) every link of every instant must be ok, else at least one instant per vehicle."""
    assert record.rows, "no instants recorded"
    for j in range(record.n_uavs):
        links = [r[f"uav{j}_link"] for r in record.rows]
        ok = np.array([link == "ok" for link in links])
        if all_links_ok:
            assert ok.all(), (j, links)
        assert ok.any(), (j, links)  # else nothing below would be checked
        errors = record.column(f"uav{j}_error_m")[ok]
        first = (np.asarray(record.instants) == record.instants[0])[ok]
        bound = np.where(first, FIRST_INSTANT_TOLERANCE_M, TRACKING_TOLERANCE_M)
        assert np.all(errors <= bound), errors
        rates = record.column(f"uav{j}_setpoint_rate_hz")[ok]
        assert np.all(rates >= MIN_SETPOINT_RATE_HZ), rates
        band = record.run["limits"]["altitude_band_m"]
        cmd = record.positions("cmd")[:, j]
        assert np.all((cmd[:, 2] >= band[0]) & (cmd[:, 2] <= band[1]))


def check_complete(out: Path, instants: int) -> RunRecord:
    for name in (RUN_JSON, SCENARIO_COPY, INSTANTS_CSV, UE_NPY, EVENTS_JSONL, TLOG, SUMMARY_JSON):
        assert (out / name).exists(), name
    record = load_run(out)
    assert record.summary is not None
    assert record.summary["completed"] is True
    assert record.summary["instants_completed"] == instants == len(record.rows)
    assert record.run["scenario"]["file_sha256"] == sha256_file(E2E_SCENARIO)
    assert record.summary["scenario_content_hash"] == record.run["scenario"]["content_hash"]
    assert record.summary["mean_sum_rate_bps"] == pytest.approx(
        float(np.mean(record.column("sum_rate_bps")))
    )
    return record


def tlog_message_types(path: Path) -> set[str]:
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    types: set[str] = set()
    while (msg := log.recv_match()) is not None:
        types.add(msg.get_type())
    return types


def test_kmeans_px4_from_the_ground(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with sim(tmp_path) as s:
        proc = subprocess.run(
            run_args(s.urls, out, instants=5),
            capture_output=True,
            text=True,
            timeout=RUN_TIMEOUT_S,
        )
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = check_complete(out, 5)
    check_network_model(record)
    check_tracking(record)
    launched = [e["launched"] for e in record.events if e["event"] == "take_off"]
    assert launched == [True, True]
    types = tlog_message_types(out / TLOG)
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"} <= types


def test_ardupilot_airborne_vehicles(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with sim(tmp_path, flavour="ardupilot", airborne_alt_m=120.0) as s:
        proc = subprocess.run(
            run_args(s.urls, out, "--flavour", "ardupilot", "--land", instants=4),
            capture_output=True,
            text=True,
            timeout=RUN_TIMEOUT_S,
        )
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = check_complete(out, 4)
    check_network_model(record)
    check_tracking(record)
    assert [e["launched"] for e in record.events if e["event"] == "take_off"] == [False, False]
    assert [e["event"] for e in record.events].count("land") == 2


def test_controller_killed_mid_run_leaves_a_readable_log(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with sim(tmp_path, airborne_alt_m=120.0) as s:
        proc = subprocess.Popen(
            run_args(s.urls, out, instants=40),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            deadline = time.monotonic() + RUN_TIMEOUT_S
            while time.monotonic() < deadline and proc.poll() is None:
                csv_path = out / INSTANTS_CSV
                if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 3:
                    break
                time.sleep(0.1)
            proc.send_signal(signal.SIGKILL)
        finally:
            proc.wait(timeout=30)
    record = load_run(out)
    assert record.summary is None  # killed: nothing after the last flushed instant
    assert len(record.rows) >= 2
    check_network_model(record)
    assert len(tlog_message_types(out / TLOG)) > 3
    # issue 14.3: replay re-scores what is complete and says the run was cut short
    replay = subprocess.run(
        [sys.executable, "-m", "uavctl", "replay", str(out), "--out", str(tmp_path / "replay")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert replay.returncode == 4, replay.stderr[-2000:]
    n = len(record.rows)
    assert f"run incomplete: {n} of 40 instants recorded" in replay.stderr
    assert f"instants {n}–39" in replay.stderr and "summary.json" in replay.stderr
    assert f"all {n} recorded sum rates match" in replay.stdout
    summary = json.loads((tmp_path / "replay" / "summary.json").read_text())
    assert summary["replay"]["incomplete"]["instants_done"] == n


def test_sigterm_holds_and_closes_the_log(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with sim(tmp_path, airborne_alt_m=120.0) as s:
        proc = subprocess.Popen(
            run_args(s.urls, out, instants=40),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + RUN_TIMEOUT_S
        while time.monotonic() < deadline and proc.poll() is None:
            csv_path = out / INSTANTS_CSV
            if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 2:
                break
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-3000:]
    record = load_run(out)
    assert record.summary is not None and record.summary["interrupted"] is True
    assert record.summary["instants_completed"] == len(record.rows) >= 1
    assert [e["event"] for e in record.events].count("hold") == 2


KEY_HEX = bytes(range(40, 72)).hex()


def test_signing_on_and_an_unsigned_controller_refused(tmp_path: Path) -> None:
    key = tmp_path / "key.hex"
    key.write_text(KEY_HEX)
    out = tmp_path / "signed"
    with sim(tmp_path, airborne_alt_m=120.0, signing_key=key) as s:
        signed = subprocess.run(
            run_args(s.urls, out, "--signing-key", str(key), instants=3),
            capture_output=True,
            text=True,
            timeout=RUN_TIMEOUT_S,
        )
        unsigned = subprocess.run(
            run_args(s.urls, tmp_path / "unsigned", "--heartbeat-timeout-s", "5", instants=3),
            capture_output=True,
            text=True,
            timeout=RUN_TIMEOUT_S,
        )
    assert signed.returncode == 0, signed.stderr[-3000:]
    record = check_complete(out, 3)
    assert record.run["signing"] is True
    check_network_model(record)
    # the vehicles' telemetry is readable without the key, but every command goes unanswered
    assert unsigned.returncode == 1, unsigned.stderr[-3000:]
    assert "no COMMAND_ACK" in unsigned.stderr
    assert load_run(tmp_path / "unsigned").rows == []


def test_vehicle_killed_and_restarted(tmp_path: Path) -> None:
    """Two simulators (one vehicle each): vehicle 0 (the first in the clock) is killed, marked
    lost, restarted, rejoins. Issue 14.5: its loss must not stall an instant — vehicle 1's own
    clock advances by one instant per instant throughout."""
    from uavctl.simlaunch import (
        flight_sim_command,
        free_consecutive_udp_ports,
        launch_homes,
        running_flight_sim,
        stop_process,
    )

    homes = launch_homes(E2E_SCENARIO)
    base = free_consecutive_udp_ports(2)
    cmds = [
        flight_sim_command([homes[k]], base + k, speed=8.0, airborne_alt_m=120.0) for k in range(2)
    ]
    urls = [f"udpin:127.0.0.1:{base + k}" for k in range(2)]
    out = tmp_path / "run"
    events = out / EVENTS_JSONL

    def wait_for_event(kind: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if events.exists() and f'"event": "{kind}"' in events.read_text():
                return
            time.sleep(0.1)
        raise AssertionError(f"no {kind!r} event within {timeout_s} s")

    with running_flight_sim(cmds[1], tmp_path / "sim1.err"):
        first = running_flight_sim(cmds[0], tmp_path / "sim0.err")
        sim0 = first.__enter__()
        proc = subprocess.Popen(
            run_args(urls, out, "--lost-timeout-s", "1.5", instants=16),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            deadline = time.monotonic() + RUN_TIMEOUT_S
            while time.monotonic() < deadline and proc.poll() is None:
                if (out / INSTANTS_CSV).exists() and len(
                    (out / INSTANTS_CSV).read_text().splitlines()
                ) >= 3:
                    break
                time.sleep(0.1)
            sim0.kill()  # the vehicle dies without a word
            sim0.wait(timeout=10)
            first.__exit__(None, None, None)
            wait_for_event("lost", 30)
            # stay dead for two more instants, so that rows record the lost state however
            # loaded the machine is (an instant here is well under a second of wall time)
            rows_at_loss = len((out / INSTANTS_CSV).read_text().splitlines())
            deadline = time.monotonic() + 60
            while (
                time.monotonic() < deadline
                and proc.poll() is None
                and len((out / INSTANTS_CSV).read_text().splitlines()) < rows_at_loss + 2
            ):
                time.sleep(0.1)
            with running_flight_sim(cmds[0], tmp_path / "sim0b.err"):
                wait_for_event("rejoined", 60)
                _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
        finally:
            stop_process(proc)
    assert proc.returncode == 0, err[-3000:]
    record = check_complete(out, 16)
    check_network_model(record)
    links = [r["uav0_link"] for r in record.rows]
    assert "lost" in links
    first_lost = links.index("lost")
    assert "ok" in links[first_lost:], links
    assert all(r["uav1_link"] == "ok" for r in record.rows)
    # Instants lie on a fixed grid of the controller's vehicle clock, so on vehicle 1's own clock
    # the 16 instants span 16 × 5 s (an instant that overruns, e.g. during the blocking rejoin,
    # shortens the next). Had the clock stalled while vehicle 0 was silent but not yet lost
    # (1.5 s wall = 12 s sim at 8×), that time would be missing from the grid: span + 12 s.
    instant_s = record.run["scenario"]["instant_s"]
    boot_start, boot_end = record.column("uav1_boot_start_s"), record.column("uav1_boot_end_s")
    span_s = boot_end[-1] - boot_start[0]
    assert abs(span_s - len(record.rows) * instant_s) < 3.0, (span_s, boot_end - boot_start)
    kinds = [e["event"] for e in record.events]
    assert {"lost", "returned", "rejoined"} <= set(kinds)
    # while lost, the vehicle stays in the network model at its last reported position. The
    # link column is the state at the start of an instant; an instant whose successor starts
    # lost too was lost throughout (the last lost one may end with the vehicle back).
    lost_throughout = [i for i, v in enumerate(links[:-1]) if v == "lost" == links[i + 1]]
    assert lost_throughout, links
    last_known = next(e for e in record.events if e["event"] == "lost")["xyz_m"]
    reported = record.positions()
    for i in lost_throughout:
        np.testing.assert_allclose(reported[i, 0], last_known)


def test_demo_short(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "uavctl", "demo", "--instants", "3", "--out", str(out), "--no-live"],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"run directory: {out}" in proc.stdout
    record = load_run(out)
    assert record.summary is not None and record.summary["completed"]
    assert len(record.rows) == 3 and record.n_uavs == 4
    assert (out / "sum_rate.png").stat().st_size > 1000
    assert (out / "tracks.png").stat().st_size > 1000
