"""The fleet launcher: N vehicles over P flight_sim processes with one port layout (vehicle i =
system id i + 1 on controller port BASE + i, whatever the split), and a real multi-process start
(real flight_sim processes, JSBSim, UDP on 127.0.0.1)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from uavctl.simlaunch import (
    VEHICLES_PER_PROCESS,
    fleet_commands,
    fleet_layout,
    running_fleet,
)


def test_layout_splits_into_balanced_contiguous_blocks() -> None:
    layout = fleet_layout(64, 4, base_port=20000)
    assert [(p.first, p.count, p.base_port) for p in layout.processes] == [
        (0, 16, 20000),
        (16, 16, 20016),
        (32, 16, 20032),
        (48, 16, 20048),
    ]
    uneven = fleet_layout(10, 3, base_port=30000)
    assert [p.count for p in uneven.processes] == [4, 3, 3]
    # Every vehicle in exactly one block, in fleet order; ids and ports follow the fleet index.
    seen = [i for p in uneven.processes for i in p.vehicle_indices]
    assert seen == list(range(10))
    for i in range(10):
        proc = uneven.process_of(i)
        assert uneven.controller_port(i) == 30000 + i == proc.base_port + (i - proc.first)
        assert proc.first_system_id + (i - proc.first) == i + 1
    assert uneven.vehicle_urls()[7] == "udpin:127.0.0.1:30007"
    assert uneven.describe()[1] == (
        "flight_sim 1: vehicles 4..6, system ids 5..7, controller ports 127.0.0.1:30004..30006"
    )


def test_default_split_and_bad_layouts() -> None:
    assert len(fleet_layout(16, base_port=20000).processes) == 1
    assert len(fleet_layout(64, base_port=20000).processes) == 64 // VEHICLES_PER_PROCESS
    assert len(fleet_layout(17, base_port=20000).processes) == 2
    with pytest.raises(ValueError, match="at least one vehicle"):
        fleet_layout(0, 1, base_port=20000)
    with pytest.raises(ValueError, match="5 processes for 4 vehicles"):
        fleet_layout(4, 5, base_port=20000)
    with pytest.raises(ValueError, match="system ids go up to 255"):
        fleet_layout(256, 16, base_port=20000)
    with pytest.raises(ValueError, match="do not fit"):
        fleet_layout(64, 4, base_port=65500)


def test_commands_give_each_process_its_homes_ports_and_ids() -> None:
    layout = fleet_layout(5, 2, base_port=20000)
    homes = [(47.0 + i * 1e-4, 8.0, 400.0) for i in range(5)]
    cmds = fleet_commands(layout, homes, speed=2.0)
    assert len(cmds) == 2

    def option(cmd: list[str], name: str) -> list[str]:
        spaced = [cmd[k + 1] for k, arg in enumerate(cmd) if arg == name]
        return spaced + [arg.split("=", 1)[1] for arg in cmd if arg.startswith(name + "=")]

    assert option(cmds[0], "--vehicles") == ["3"] and option(cmds[1], "--vehicles") == ["2"]
    assert option(cmds[0], "--base-port") == ["20000"]
    assert option(cmds[1], "--base-port") == ["20003"]
    assert option(cmds[0], "--first-system-id") == []  # the default, 1
    assert option(cmds[1], "--first-system-id") == ["4"]
    assert option(cmds[1], "--home") == [
        f"{47.0 + i * 1e-4:.9f},8.000000000,400.000" for i in (3, 4)
    ]
    with pytest.raises(ValueError, match="4 homes for a fleet of 5"):
        fleet_commands(layout, homes[:4], speed=1.0)


def test_fleet_over_two_processes_reports_on_its_ports(tmp_path: Path) -> None:
    layout = fleet_layout(5, 2)
    listeners = []
    for i in range(layout.n_vehicles):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", layout.controller_port(i)))
        s.setblocking(False)
        listeners.append(s)
    homes = [(47.397742 + i * 2e-4, 8.545594, 488.0) for i in range(5)]
    cmds = fleet_commands(layout, homes, speed=5.0, airborne_alt_m=10.0)
    parsers = [mavlink2.MAVLink(None) for _ in listeners]
    for p in parsers:
        p.robust_parsing = True
    heard: dict[int, set[int]] = {i: set() for i in range(5)}
    positions: dict[int, tuple[int, int]] = {}
    try:
        with running_fleet(cmds, tmp_path) as procs:
            assert len(procs) == 2
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline and (
                any(not ids for ids in heard.values()) or len(positions) < 5
            ):
                for i, (sock, parser) in enumerate(zip(listeners, parsers, strict=True)):
                    try:
                        data = sock.recv(4096)
                    except BlockingIOError:
                        continue
                    for msg in parser.parse_buffer(data) or []:
                        if msg.get_type() == "HEARTBEAT":
                            heard[i].add(msg.get_srcSystem())
                        elif msg.get_type() == "GLOBAL_POSITION_INT":
                            positions[i] = (msg.lat, msg.relative_alt)
                time.sleep(0.002)
            assert all(p.poll() is None for p in procs)  # both still running
    finally:
        for s in listeners:
            s.close()
    # Vehicle i speaks only as system id i + 1, on port BASE + i, whichever process runs it.
    assert heard == {i: {i + 1} for i in range(5)}
    # Each reports its own home (distinct latitudes in fleet order), airborne near 10 m.
    lats = [positions[i][0] for i in range(5)]
    assert lats == sorted(lats) and len(set(lats)) == 5
    assert all(abs(positions[i][1] - 10_000) < 1_500 for i in range(5))
    assert (tmp_path / "flight_sim0.stderr.txt").exists()
    assert (tmp_path / "flight_sim1.stderr.txt").exists()
