"""`uavctl sim --processes P`: the same fleet as one process, over P real flight_sim processes
(JSBSim, MAVLink over UDP on 127.0.0.1), its printed layout usable by a client, and a clean stop."""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from queue import Empty, Queue

import pytest
from pymavlink import mavutil

from flight_sim.cli import build_config
from flight_sim.cli import configure as configure_flight_sim
from flight_sim.runner import failsafe_timeouts_s, vehicle_homes
from uavctl import simlaunch
from uavctl.cli import main
from uavctl.simfleet import plan_fleet
from uavctl.simlaunch import free_consecutive_udp_ports

REPO = Path(__file__).resolve().parents[1]


def _sim_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    configure_flight_sim(parser)
    return parser.parse_args(argv)


def test_processes_run_the_one_process_fleet() -> None:
    """Each process's command line, read back by flight_sim's own parser, is its block of the
    fleet that one process would run: homes of the one grid, ids, ports, timeouts, options."""
    one = [
        "--vehicles", "5", "--speed", "7", "--home=-33.9,151.2,10", "--spacing-m", "25",
        "--base-port", "21000", "--bind-port", "22000", "--gcs-port", "23000",
        "--gcs-port-per-vehicle", "--wind=-3,1.5", "--turbulence", "2", "--seed", "9",
        "--alt-band", "5,300", "--takeoff-alt", "4", "--gcs-loss-action", "land",
        "--airborne-alt", "50",
    ]  # fmt: skip
    whole = build_config(_sim_args(one))
    plan = plan_fleet(whole, 2, signing_key=None, duration_s=None, status_interval_s=0.0)
    # each command after its `python -m flight_sim`
    parts = [build_config(_sim_args(cmd[3:])) for cmd in plan.commands]
    assert [c.vehicles for c in parts] == [3, 2]
    assert [c.first_system_id for c in parts] == [1, 4]
    assert [c.base_port for c in parts] == [21000, 21003]
    assert [c.bind_port for c in parts] == [22000, 22003]
    assert [c.gcs_port for c in parts] == [23000, 23003]
    homes = [h for c in parts for h in vehicle_homes(c)]
    expected = vehicle_homes(whole)  # the grid of 5 around the one home, not two grids of 3 and 2
    assert len(homes) == 5
    for got, want in zip(homes, expected, strict=True):
        assert got.lat_deg == pytest.approx(want.lat_deg, abs=1e-9)
        assert got.lon_deg == pytest.approx(want.lon_deg, abs=1e-9)
        assert got.alt_m == pytest.approx(want.alt_m, abs=1e-3)
    for c in parts:
        assert failsafe_timeouts_s(c) == failsafe_timeouts_s(whole) == (35.0, 7.0)
        assert c.wind == whole.wind and c.seed == 9 and c.gcs_loss_action == whole.gcs_loss_action
        assert c.alt_band_m == (5.0, 300.0) and c.takeoff_alt_m == 4.0
        assert c.airborne_alt_m == 50.0 and c.speed == 7.0 and c.gcs_port_per_vehicle
    assert plan.describe()[1] == (
        "flight_sim 1: vehicles 3..4, system ids 4..5, controller ports 127.0.0.1:21003..21004, "
        "listening on 22003..22004"
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--vehicles", "4", "--processes", "0"], "--processes 0: must be 1..--vehicles (4)"),
        (["--vehicles", "4", "--processes", "5"], "--processes 5: must be 1..--vehicles (4)"),
        (["--vehicles", "4", "--processes", "2", "--first-system-id", "9"], "--first-system-id 9"),
        (["--vehicles", "4", "--processes", "2", "--base-port", "0"], "--base-port 0"),
        (["--vehicles", "4", "--processes", "2", "--home", "1,2,3", "--home", "1,2,3"], "--home"),
        (["--vehicles", "4", "--log-dir", "somewhere"], "--log-dir somewhere: only with"),
    ],
)
def test_bad_process_counts_are_refused_before_anything_starts(
    argv: list[str],
    message: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
) -> None:
    monkeypatch.chdir(tmp_path)

    def no_start(*args: object, **kwargs: object) -> None:
        raise AssertionError("a flight_sim process was started")

    monkeypatch.setattr(simlaunch.subprocess, "Popen", no_start)
    assert main(["sim", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("uavctl sim: ") and message in err, err
    assert list(tmp_path.iterdir()) == []  # nothing written (no log folder)


def test_a_process_that_fails_stops_the_fleet(tmp_path: Path) -> None:
    """Vehicle 2's listen port is taken: process 1 cannot start; uavctl sim says which and
    why, stops process 0 and exits 1."""
    base = free_consecutive_udp_ports(4)
    bind = free_consecutive_udp_ports(4)
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        taken.bind(("127.0.0.1", bind + 2))
        cmd = [sys.executable, "-m", "uavctl", "sim", "--processes", "2", "--vehicles", "4"]
        cmd += ["--base-port", str(base), "--bind-port", str(bind), "--status-interval", "0"]
        # TMPDIR: the kept log folder lands in tmp_path
        env = {**os.environ, "PYTHONPATH": str(REPO), "TMPDIR": str(tmp_path)}
        done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=90)
    finally:
        taken.close()
    assert done.returncode == 1, done
    assert "READY" not in done.stdout
    assert "flight_sim1.stderr.txt" in done.stderr and "in use" in done.stderr, done.stderr
    kept = re.search(r"flight_sim logs kept in (\S+)", done.stderr)
    assert kept is not None, done.stderr
    assert Path(kept.group(1)).parent == tmp_path
    assert (Path(kept.group(1)) / "flight_sim0.stderr.txt").exists()


def test_sim_processes_serve_heartbeats_and_stop_on_sigterm(tmp_path: Path) -> None:
    base = free_consecutive_udp_ports(4)
    logs = tmp_path / "logs"
    cmd = [sys.executable, "-m", "uavctl", "sim", "--processes", "2", "--vehicles", "4"]
    cmd += ["--speed", "20", "--base-port", str(base), "--bind-port", "0"]
    cmd += ["--status-interval", "0", "--log-dir", str(logs)]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with open(tmp_path / "uavctl-sim.stderr.txt", "w") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, env=env)
    links: list[mavutil.mavfile] = []
    pids: list[int] = []
    try:
        assert proc.stdout is not None
        # A thread reads the lines: select() on a buffered text pipe misses buffered lines.
        queue: Queue[str] = Queue()
        stdout = proc.stdout
        threading.Thread(target=lambda: [queue.put(x.strip()) for x in stdout], daemon=True).start()
        lines: list[str] = []
        deadline = time.monotonic() + 60.0
        while "READY" not in lines and time.monotonic() < deadline and proc.poll() is None:
            with contextlib.suppress(Empty):
                lines.append(queue.get(timeout=0.5))
        assert lines[-1:] == ["READY"], (lines, (tmp_path / "uavctl-sim.stderr.txt").read_text())
        assert lines[0].startswith(
            f"flight_sim 0: vehicles 0..1, system ids 1..2, controller ports "
            f"127.0.0.1:{base}..{base + 1}, pid "
        )
        assert lines[1].startswith(
            f"flight_sim 1: vehicles 2..3, system ids 3..4, controller ports "
            f"127.0.0.1:{base + 2}..{base + 3}, pid "
        )
        pids += [int(re.search(r"pid (\d+)$", line).group(1)) for line in lines[:2]]  # type: ignore[union-attr]
        urls = re.findall(r"--vehicle (\S+)", lines[2])
        assert urls == [f"udpin:127.0.0.1:{base + i}" for i in range(4)]
        # A client connects where the printed layout says: vehicle 0 (process 0), 2 (process 1).
        for vehicle in (0, 2):
            links.append(mavutil.mavlink_connection(urls[vehicle], source_system=250))
        for vehicle, link in zip((0, 2), links, strict=True):
            beat = link.recv_match(type="HEARTBEAT", blocking=True, timeout=10.0)
            assert beat is not None, f"no HEARTBEAT on {urls[vehicle]}"
            assert beat.get_srcSystem() == vehicle + 1
        assert all(_alive(pid) for pid in pids)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30.0) == 0
        deadline = time.monotonic() + 5.0
        while any(_alive(pid) for pid in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(pid) for pid in pids), "a flight_sim process outlived uavctl sim"
        assert sorted(p.name for p in logs.iterdir()) == [
            "flight_sim0.stderr.txt",
            "flight_sim1.stderr.txt",
        ]
        assert "system ids" not in (logs / "flight_sim1.stderr.txt").read_text()
        assert "3@" in (logs / "flight_sim1.stderr.txt").read_text()  # its start line: sysid 3
    finally:
        for link in links:
            link.close()
        if proc.poll() is None:  # a failed check: stop it the way a user would, then for sure
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=20.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for pid in pids:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (a zombie has exited, its parent not reaped)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_port_block_lies_below_the_ephemeral_range(tmp_path: Path, monkeypatch) -> None:
    """The controller's block is drawn where no ephemeral bind (the vehicles' own sockets) can
    land; every port of it binds; without a readable range it still returns a free block."""
    count = 64
    ephemeral = simlaunch.ephemeral_port_range()
    for _ in range(5):
        base = simlaunch.free_consecutive_udp_ports(count)
        if ephemeral is not None:
            assert base >= simlaunch.LOWEST_BLOCK_PORT and base + count <= ephemeral[0]
        socks = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
        finally:
            for s in socks:
                s.close()
    fake = tmp_path / "range"
    fake.write_text("20050 60999\n")  # too little room below: a kernel-chosen start instead
    monkeypatch.setattr(simlaunch, "EPHEMERAL_RANGE_FILE", fake)
    assert simlaunch.ephemeral_port_range() == (20050, 60999)
    assert 1024 <= simlaunch.free_consecutive_udp_ports(count) <= 65535 - count
    monkeypatch.setattr(simlaunch, "EPHEMERAL_RANGE_FILE", tmp_path / "missing")
    assert simlaunch.ephemeral_port_range() is None
