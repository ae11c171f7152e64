"""Integration: the controller-side layer against a real `python -m flight_sim` subprocess
(JSBSim vehicles, their own MAVLink endpoint), over loopback UDP."""

from __future__ import annotations

import importlib.util
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from uavctl.mavlink import (
    CommandTimeoutError,
    FleetLink,
    FlightMode,
    PositionTarget,
    SetpointStreamer,
    SigningConfig,
    VehicleLink,
    arm,
    set_mode,
    take_off,
)
from uavctl.simlaunch import free_consecutive_udp_ports

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("flight_sim.cli") is None
    or importlib.util.find_spec("jsbsim") is None,
    reason="flight_sim / jsbsim not available",
)

SPEED = 2.0  # sim s per wall s: short, yet our 20 Hz wall stream stays > 2 Hz in sim time
READY_TIMEOUT_S = 30.0
KEY = bytes(range(100, 132))


@contextmanager
def flight_sim(tmp_path: Path, vehicles: int, *extra: str) -> Iterator[int]:
    base = free_consecutive_udp_ports(vehicles)
    cmd = [sys.executable, "-m", "flight_sim", "--vehicles", str(vehicles), "--speed", str(SPEED)]
    cmd += ["--base-port", str(base), "--bind-port", "0", "--duration", "300", *extra]
    with open(tmp_path / "flight_sim.err", "w") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            ready, _, _ = select.select([proc.stdout], [], [], READY_TIMEOUT_S)
            assert ready and proc.stdout.readline().strip() == "READY", "flight_sim not READY"
            yield base
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)


def _fly(fleet: FleetLink, flavour: str) -> None:
    states = fleet.wait_heartbeats(timeout_s=10)
    assert all(s.flavour is not None and s.flavour.value == flavour for s in states)
    for link in fleet:
        link.request_message_interval("LOCAL_POSITION_NED", 20.0)
        link.wait_for(lambda s: s.home is not None and s.has_local_position, 5, "home + position")
    with SetpointStreamer(rate_hz=20) as streamer:
        take_off(fleet.vehicles, streamer, altitude_m=10.0, timeout_s=30)
        link = fleet[0]
        s = link.state()
        goal = PositionTarget(s.north_m + 15.0, s.east_m - 10.0, -12.0)
        streamer.set_target(link, goal)
        link.wait_for(
            lambda x: (
                abs(x.north_m - goal.north_m) < 0.5
                and abs(x.east_m - goal.east_m) < 0.5
                and abs(x.down_m - goal.down_m) < 0.5
            ),
            30,
            "arrival at the setpoint",
        )
        assert streamer.achieved_rate_hz(link) >= 10.0
        for v in fleet:
            streamer.clear(v)
            set_mode(v, FlightMode.HOLD, confirm_timeout_s=5)


def test_px4_fleet_takes_off_and_tracks(tmp_path: Path) -> None:
    with flight_sim(tmp_path, 2, "--flavour", "px4") as base:
        urls = [f"udpin:127.0.0.1:{base + k}" for k in range(2)]
        with FleetLink(urls, tlog_path=tmp_path / "run.tlog") as fleet:
            _fly(fleet, "px4")
    assert (tmp_path / "run.tlog").stat().st_size > 1000


def test_ardupilot_signed_and_unsigned_refused(tmp_path: Path) -> None:
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex())
    with flight_sim(tmp_path, 1, "--flavour", "ardupilot", "--signing-key", str(key_file)) as base:
        url = f"udpin:127.0.0.1:{base}"
        with FleetLink([url], signing=SigningConfig.from_file(key_file)) as fleet:
            _fly(fleet, "ardupilot")
        time.sleep(0.2)
        with VehicleLink.open(url) as unsigned:
            unsigned.wait_heartbeat(5)  # its telemetry is readable without the key
            with pytest.raises(CommandTimeoutError):
                arm(unsigned, timeout_s=0.3, attempts=2)
