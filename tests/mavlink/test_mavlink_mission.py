"""uavctl/mavlink/mission.py against the real simulator (flight_sim in a thread, loopback UDP)
and against a fake vehicle that does not speak the mission protocol."""

from __future__ import annotations

import importlib.util
import math
import threading
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.ports import free_udp_port
from uavctl.mavlink import AreaBox, ScenarioFrame, VehicleLink
from uavctl.mavlink.mission import (
    FENCE,
    MISSION,
    PlanItem,
    clear_plan,
    download_plan,
    install_area_fence,
    upload_plan,
)
from uavctl.mavlink.telemetry import Flavour

needs_flight_sim = pytest.mark.skipif(
    importlib.util.find_spec("jsbsim") is None, reason="jsbsim not available"
)


@pytest.fixture(params=[Flavour.PX4, Flavour.ARDUPILOT], ids=["px4", "ardupilot"])
def sim_link(request) -> Iterator[tuple[object, VehicleLink, Flavour]]:
    from flight_sim.flavours import Flavour as SimFlavour
    from flight_sim.runner import Runner, SimConfig

    port = free_udp_port()
    flavour = request.param
    runner = Runner(
        SimConfig(speed=5.0, base_port=port, bind_port=0, flavour=SimFlavour(flavour.value),
                  gcs_timeout_s=60.0)
    )  # fmt: skip
    stop = threading.Event()
    thread = threading.Thread(target=runner.run, kwargs={"stop": stop}, daemon=True)
    thread.start()
    link = VehicleLink.open(f"udpin:127.0.0.1:{port}")
    try:
        link.wait_heartbeat(10)
        yield runner, link, flavour
    finally:
        link.close()
        stop.set()
        thread.join(10)
        runner.close()


@needs_flight_sim
def test_area_fence_round_trip_on_the_simulator(sim_link) -> None:
    runner, link, flavour = sim_link
    v = runner.vehicles[0]
    home = v.vehicle.home
    # A 400 m x 300 m area whose south-west corner is 100 m south-west of the vehicle.
    lat0, lon0, _ = v.vehicle.frame.geodetic_from_ned(-100.0, -100.0, 0.0)
    frame = ScenarioFrame(lat0, lon0, home.alt_m)
    area = AreaBox(0.0, 400.0, 0.0, 300.0)
    report = install_area_fence(link, frame, area, (50.0, 150.0), flavour)
    assert report.ok, report.error
    assert len(report.vertices) == 4
    zones = v.fence.plan.zones
    assert len(zones) == 1 and zones[0].inclusion
    # The polygon is the area grown by the margin (25 m), in the vehicle's own frame.
    assert v.fence.allows(0.0, 0.0)
    assert v.fence.allows(-100.0 - 20.0, -100.0 - 20.0)
    assert not v.fence.allows(-100.0 - 30.0, 0.0)
    assert not v.fence.allows(0.0, 300.0 + 30.0)
    assert v.params.fence_alt_max_m == pytest.approx(160.0)
    if flavour is Flavour.ARDUPILOT:
        assert report.alt_min_m == pytest.approx(40.0) and v.params.fence_alt_min_m == 40.0
    else:
        assert report.alt_min_m is None  # PX4 has no minimum-altitude fence
    assert report.as_event()["ok"] is True


@needs_flight_sim
def test_mission_upload_download_clear_on_the_simulator(sim_link) -> None:
    runner, link, _ = sim_link
    v = runner.vehicles[0]
    lat, lon, _ = v.vehicle.frame.geodetic_from_ned(30.0, 10.0, 0.0)
    rel = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [
        PlanItem(mavlink2.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 10.0, frame=rel),
        PlanItem(mavlink2.MAV_CMD_NAV_WAYPOINT, lat, lon, 12.0, (1.0, 2.0, 0, math.nan), rel),
        PlanItem(mavlink2.MAV_CMD_NAV_LAND, lat, lon, 0.0, frame=rel),
    ]
    upload_plan(link, items, MISSION)
    back = download_plan(link, MISSION)
    assert [b.command for b in back] == [it.command for it in items]
    assert back[1].lat_deg == pytest.approx(lat, abs=1e-7) and back[1].alt_m == 12.0
    assert len(v.missions.mission) == 3
    clear_plan(link, MISSION)
    assert download_plan(link, MISSION) == [] and v.missions.mission == []
    assert download_plan(link, FENCE) == []


def test_a_vehicle_without_the_mission_protocol_is_reported(make_fake, udp_port: int) -> None:
    make_fake(udp_port)
    link = VehicleLink.open(f"udpin:127.0.0.1:{udp_port}")
    try:
        link.wait_heartbeat(5)
        frame = ScenarioFrame(47.397742, 8.545594, 488.0)
        report = install_area_fence(link, frame, AreaBox(0, 100, 0, 100), (10.0, 50.0), Flavour.PX4)
        assert not report.ok
        assert "fence upload timed out" in (report.error or "")
    finally:
        link.close()


def _geofence_events(run_dir) -> list[dict]:
    import json

    lines = (run_dir / "events.jsonl").read_text().splitlines()
    return [e for e in map(json.loads, lines) if e["event"] == "geofence"]


@needs_flight_sim
def test_a_controller_run_uploads_and_reads_back_each_vehicles_fence(tmp_path) -> None:
    from tests.controller.flight_helpers import E2E_SCENARIO, sim
    from uavctl.controller import RunConfig, run_controller

    out = tmp_path / "run"
    with sim(tmp_path, airborne_alt_m=120.0) as s:
        result = run_controller(
            RunConfig(E2E_SCENARIO, "kmeans", s.urls, out, instants=2, live=False)
        )
    assert result.summary["completed"]
    events = _geofence_events(out)
    assert [e["vehicle"] for e in events] == [0, 1]
    for e in events:
        assert e["ok"] is True and e["error"] is None
        assert len(e["vertices_deg"]) == 4
        assert e["alt_max_above_home_m"] > 0


def test_a_vehicle_refusing_the_fence_is_reported_and_not_flown(make_fake, tmp_path) -> None:
    from tests.controller.flight_helpers import E2E_SCENARIO
    from uavctl.commands.demo import free_consecutive_udp_ports
    from uavctl.controller import RunAbortedError, RunConfig, run_controller

    base = free_consecutive_udp_ports(2)
    fakes = [make_fake(base + k, system_id=k + 1) for k in range(2)]
    urls = [f"udpin:127.0.0.1:{base + k}" for k in range(2)]
    out = tmp_path / "run"
    with pytest.raises(RunAbortedError, match="geofence refused, not flown"):
        run_controller(RunConfig(E2E_SCENARIO, "kmeans", urls, out, instants=2, live=False))
    events = _geofence_events(out)
    assert len(events) == 2 and not any(e["ok"] for e in events)
    for fake in fakes:  # never armed, never told to take off
        assert fake.commands_named(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM) == []
        assert fake.commands_named(mavlink2.MAV_CMD_NAV_TAKEOFF) == []
