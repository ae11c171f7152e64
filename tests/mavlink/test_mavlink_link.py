"""VehicleLink / FleetLink over real loopback UDP against fake vehicles."""

from __future__ import annotations

import itertools
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavctl.mavlink import FleetLink, HeartbeatTimeoutError, VehicleLink, VehicleSpec
from uavctl.mavlink.telemetry import Flavour


def _url(port: int) -> str:
    return f"udpin:127.0.0.1:{port}"


def test_vehicle_spec_parse() -> None:
    assert VehicleSpec.parse("udpin:0.0.0.0:14540") == VehicleSpec("udpin:0.0.0.0:14540")
    assert VehicleSpec.parse("udpin:0.0.0.0:14550#3") == VehicleSpec("udpin:0.0.0.0:14550", 3)
    with pytest.raises(ValueError, match="system id"):
        VehicleSpec.parse("udpin:0.0.0.0:14550#x")


def test_heartbeat_and_telemetry(udp_port: int, make_fake) -> None:
    make_fake(udp_port, system_id=3)
    with VehicleLink.open(_url(udp_port)) as link:
        state = link.wait_heartbeat(timeout_s=5)
        assert link.system_id == 3 and state.flavour is Flavour.PX4
        state = link.wait_for(lambda s: s.home is not None and s.has_local_position, 5, "telemetry")
        assert state.home is not None and state.home.lat_deg == pytest.approx(47.397742, abs=1e-6)
        assert state.down_m == pytest.approx(0.0) and state.landed_state == 1  # ON_GROUND
        assert state.time_boot_ms is not None and state.lat_deg == pytest.approx(47.397742, 1e-6)


def test_heartbeat_timeout_names_vehicle(udp_port: int) -> None:
    with VehicleLink.open(_url(udp_port), system_id=7) as link:
        t0 = time.monotonic()
        with pytest.raises(HeartbeatTimeoutError) as err:
            link.wait_heartbeat(timeout_s=0.5)
        assert time.monotonic() - t0 < 3.0
    text = str(err.value)
    assert _url(udp_port) in text and "system id 7" in text and "nothing received" in text


def test_fleet_timeout_lists_every_missing_vehicle(udp_port: int, make_fake) -> None:
    make_fake(udp_port, system_id=1)
    specs = [f"{_url(udp_port)}#1", f"{_url(udp_port)}#2"]
    with FleetLink(specs) as fleet, pytest.raises(HeartbeatTimeoutError) as err:
        fleet.wait_heartbeats(timeout_s=1.5)
    text = str(err.value)
    assert "1 of 2" in text and "system id 2" in text and "heard system ids [1]" in text


def test_gcs_heartbeat_rate(udp_port: int, make_fake) -> None:
    fake = make_fake(udp_port)
    with VehicleLink.open(_url(udp_port)) as link:
        link.wait_heartbeat(5)
        time.sleep(3.2)
        with fake.lock:
            times = list(fake.gcs_heartbeat_times)
    # 1 Hz: over ~3 s the vehicle hears 2..5 (first ones go nowhere until it sent to us)
    assert 2 <= len(times) <= 5
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert all(0.5 < g < 1.8 for g in gaps), gaps


def test_set_message_interval_acked(udp_port: int, make_fake) -> None:
    fake = make_fake(udp_port, position_hz=5)
    with VehicleLink.open(_url(udp_port)) as link:
        link.wait_heartbeat(5)
        link.request_message_interval("LOCAL_POSITION_NED", 50.0)
        assert fake.intervals_us[mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == pytest.approx(20000)
        before = link.message_count("LOCAL_POSITION_NED")
        time.sleep(1.0)
        assert link.message_count("LOCAL_POSITION_NED") - before >= 20  # ~50 expected
        link.request_message("HOME_POSITION")


def test_shared_url_routes_by_system_id(udp_port: int, make_fake) -> None:
    fakes = [
        make_fake(udp_port, system_id=k, home=(47.0 + k * 1e-3, 8.0, 400.0)) for k in (1, 2, 3)
    ]
    specs = [f"{_url(udp_port)}#{k}" for k in (3, 1, 2)]
    with FleetLink(specs) as fleet:
        states = fleet.wait_heartbeats(timeout_s=5)
        assert [s.system_id for s in states] == [3, 1, 2]
        for link in fleet:
            st = link.wait_for(lambda s: s.home is not None, 5, "home")
            assert st.home.lat_deg == pytest.approx(47.0 + link.system_id * 1e-3, abs=1e-6)
        # a command reaches only its own vehicle (the endpoint answers each on its own address)
        fleet[0].request_message_interval("ATTITUDE", 2.0)
        assert mavlink2.MAVLINK_MSG_ID_ATTITUDE in fakes[2].intervals_us
        assert mavlink2.MAVLINK_MSG_ID_ATTITUDE not in fakes[0].intervals_us


def test_link_lost_and_recovered(udp_port: int, make_fake) -> None:
    fake = make_fake(udp_port, heartbeat_hz=20)
    with VehicleLink.open(_url(udp_port)) as link:
        link.wait_heartbeat(5)
        link.request_message_interval("LOCAL_POSITION_NED", 20.0)
        assert not link.is_lost(timeout_s=1.0)
        fake.pause()
        time.sleep(1.5)
        assert link.is_lost(timeout_s=1.0)
        fake.intervals_us.clear()
        time.sleep(2.0)  # > LINK_GAP_S in all
        fake.resume()
        link.wait_heartbeat(5)
        assert not link.is_lost(timeout_s=1.0)
        assert link.recovery_count == 1
        # the remembered stream request is re-sent after a recovery (1 Hz tick)
        deadline = time.monotonic() + 3.0
        while mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED not in fake.intervals_us:
            assert time.monotonic() < deadline, "interval not re-requested"
            time.sleep(0.05)


def test_vehicle_restart_on_new_port(udp_port: int, make_fake) -> None:
    first = make_fake(udp_port, system_id=1)
    with VehicleLink.open(_url(udp_port)) as link:
        link.wait_for(lambda s: s.time_boot_ms is not None and s.time_boot_ms > 1500, 5, "uptime")
        first.close()
        second = make_fake(udp_port, system_id=1)  # new process: new source port, clock reset
        link.wait_for(lambda s: s.reboot_count == 1, 5, "reboot detection")
        link.request_message_interval("ATTITUDE", 1.0)  # must reach the new address
        assert mavlink2.MAVLINK_MSG_ID_ATTITUDE in second.intervals_us
