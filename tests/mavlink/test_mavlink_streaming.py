"""Setpoint streaming rate to 16 vehicles, signing, and the tlog."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavctl.mavlink import (
    CommandTimeoutError,
    FleetLink,
    HeartbeatTimeoutError,
    PositionTarget,
    SetpointStreamer,
    SigningConfig,
    VehicleLink,
    arm,
    load_signing_key,
)

N_VEHICLES = 16
STREAM_WINDOW_S = 2.0
MIN_RATE_HZ = 10.0
KEY = bytes(range(32))


def test_setpoint_rate_16_vehicles(make_fake) -> None:
    from tests.ports import free_udp_port

    ports = [free_udp_port() for _ in range(N_VEHICLES)]
    # position telemetry kept slow: this test is about the controller's outgoing rate
    fakes = [
        make_fake(p, system_id=k + 1, heartbeat_hz=2, position_hz=2) for k, p in enumerate(ports)
    ]
    with FleetLink([f"udpin:127.0.0.1:{p}" for p in ports]) as fleet:
        fleet.wait_heartbeats(timeout_s=8)
        with SetpointStreamer(rate_hz=20) as streamer:
            for k, link in enumerate(fleet):
                streamer.set_target(link, PositionTarget(float(k), 0.0, -20.0))
            counts0 = [len(f.setpoints) for f in fakes]
            time.sleep(STREAM_WINDOW_S)
            counts1 = [len(f.setpoints) for f in fakes]
            achieved = [streamer.achieved_rate_hz(link) for link in fleet]
    received_hz = [(b - a) / STREAM_WINDOW_S for a, b in zip(counts0, counts1, strict=True)]
    assert min(received_hz) >= MIN_RATE_HZ, received_hz
    assert min(achieved) >= MIN_RATE_HZ, achieved
    assert max(achieved) <= 25.0  # the streamer does not burst above its rate


def test_shared_url_streams_only_to_each_target(udp_port: int, make_fake) -> None:
    fakes = [make_fake(udp_port, system_id=k) for k in (1, 2)]
    with FleetLink([f"udpin:127.0.0.1:{udp_port}#1", f"udpin:127.0.0.1:{udp_port}#2"]) as fleet:
        fleet.wait_heartbeats(5)
        with SetpointStreamer(rate_hz=20) as streamer:
            streamer.set_target(fleet[1], PositionTarget(1.0, 2.0, -3.0))
            time.sleep(0.5)
    assert not fakes[0].setpoints and len(fakes[1].setpoints) >= 3


def test_signing_key_file_formats(tmp_path: Path) -> None:
    hex_file = tmp_path / "key.hex"
    hex_file.write_text(KEY.hex().upper() + "\n")
    raw_file = tmp_path / "key.bin"
    raw_file.write_bytes(KEY)
    assert load_signing_key(hex_file) == KEY == load_signing_key(raw_file)
    bad = tmp_path / "bad"
    bad.write_text("abc")
    with pytest.raises(ValueError, match="bad: expected 64 hex"):
        load_signing_key(bad)


def test_signed_commands_accepted_unsigned_dropped(udp_port: int, make_fake) -> None:
    fake = make_fake(udp_port, signing_key=KEY, sign_outgoing=False)  # unsigned telemetry
    with VehicleLink.open(f"udpin:127.0.0.1:{udp_port}", signing=SigningConfig(KEY)) as link:
        link.wait_heartbeat(5)
        arm(link)  # signed, accepted
        assert fake.armed and fake.rejected_signature == 0
    with VehicleLink.open(f"udpin:127.0.0.1:{udp_port}") as unsigned_link:
        unsigned_link.wait_heartbeat(5)
        with pytest.raises(CommandTimeoutError, match="no COMMAND_ACK"):
            arm(unsigned_link, timeout_s=0.3, attempts=2)
    assert fake.rejected_signature >= 2


def test_wrongly_signed_telemetry_rejected(udp_port: int, make_fake) -> None:
    make_fake(udp_port, signing_key=bytes(32), sign_outgoing=True)  # a different key
    config = SigningConfig(KEY)
    with VehicleLink.open(f"udpin:127.0.0.1:{udp_port}", signing=config) as link:
        with pytest.raises(HeartbeatTimeoutError, match="signature"):
            link.wait_heartbeat(1.0)
        assert link.bad_signature_count > 0


def test_tlog_readable_by_mavutil_and_mavlogdump(tmp_path: Path, udp_port: int, make_fake) -> None:
    make_fake(udp_port)
    tlog = tmp_path / "traffic.tlog"
    with FleetLink([f"udpin:127.0.0.1:{udp_port}"], tlog_path=tlog) as fleet:
        fleet.wait_heartbeats(5)
        fleet[0].request_message_interval("LOCAL_POSITION_NED", 10.0)
        time.sleep(0.3)
    reader = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    types: dict[tuple[str, int], int] = {}
    while (msg := reader.recv_msg()) is not None:
        key = (msg.get_type(), msg.get_srcSystem())
        types[key] = types.get(key, 0) + 1
    reader.close()
    assert types.get(("HEARTBEAT", 1), 0) >= 1  # received
    assert types.get(("HEARTBEAT", 255), 0) >= 1  # sent by us
    assert types.get(("COMMAND_LONG", 255), 0) >= 1 and types.get(("COMMAND_ACK", 1), 0) >= 1
    mavlogdump = Path(sys.executable).parent / "mavlogdump.py"
    if not mavlogdump.exists():
        mavlogdump = Path(shutil.which("mavlogdump.py") or "")
    if not mavlogdump.is_file():
        pytest.skip("mavlogdump.py not installed")
    out = subprocess.run(
        [sys.executable, str(mavlogdump), "--types", "COMMAND_ACK", str(tlog)],
        capture_output=True,
        text=True,
        timeout=30,
        env={**os.environ, "MAVLINK20": "1"},
        check=True,
    )
    interval_cmd = f"command : {mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL},"
    assert "COMMAND_ACK" in out.stdout and interval_cmd in out.stdout, out.stdout


def test_tlog_writer_keeps_every_record_from_many_threads(tmp_path: Path) -> None:
    """Eight threads write at once: after close every record is in the file, whole, once, in each
    thread's own order; writes after close are ignored, a second close is harmless."""
    import threading

    from uavctl.mavlink import TlogWriter

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    per_thread = 400
    writer = TlogWriter(tmp_path / "t.tlog")

    def send(k: int) -> None:
        for i in range(per_thread):
            msg = mav.named_value_int_encode(i, f"t{k}".encode(), i)
            writer.write(msg.pack(mavlink2.MAVLink(None, srcSystem=k + 1, srcComponent=1)))

    threads = [threading.Thread(target=send, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    writer.close()
    writer.write(b"late")
    writer.close()
    assert writer.records_written == 8 * per_thread
    log = mavutil.mavlink_connection(str(tmp_path / "t.tlog"))
    seen: dict[int, list[int]] = {}
    while (m := log.recv_match(type="NAMED_VALUE_INT")) is not None:
        seen.setdefault(m.get_srcSystem(), []).append(m.value)
    assert sorted(seen) == list(range(1, 9))
    assert all(v == list(range(per_thread)) for v in seen.values())
