"""The gRPC MAVSDK-Python (``mavsdk_grpc``, with its bundled ``mavsdk_server``) flying a flight_sim
PX4 vehicle over loopback UDP: take-off/land, geofence, mission and orbit, the flows issue 16 found
failing with the gRPC package.

Each test starts the real ``mavsdk_server`` binary the package ships (``System()`` with no server
address), on a free gRPC port, connected to the simulator's udpin port on 127.0.0.1. Assertions
read the vehicle's own state from the runner as well as what MAVSDK reports back.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Iterator
from typing import Any

import pytest

from flight_sim.flavours import Flavour
from flight_sim.modes import Mode
from flight_sim.runner import SimConfig
from tests.flight_sim.test_third_party_clients import (
    SPEED,
    TAKEOFF_M,
    WAIT_WALL_S,
    SimThread,
)
from tests.ports import free_tcp_port, free_udp_port

# the package locates its bundled binary with the deprecated importlib.resources.path
pytestmark = pytest.mark.filterwarnings("ignore:path is deprecated:DeprecationWarning")


@pytest.fixture
def px4_sim() -> Iterator[tuple[SimThread, int]]:
    # Skipped here, in setup, not at import: tests/conftest.py's CI hook sees setup skips (a
    # module-level importorskip is a collection skip and would pass unnoticed under CI=true).
    pytest.importorskip("mavsdk_grpc", reason="mavsdk_grpc (gRPC MAVSDK-Python) is not installed")
    port = free_udp_port()
    config = SimConfig(
        vehicles=1,
        speed=SPEED,
        flavour=Flavour.PX4,
        base_port=port,
        bind_port=0,
        gcs_timeout_s=60.0,  # mavsdk_server heartbeats at 1 Hz wall = every SPEED sim seconds
        takeoff_alt_m=TAKEOFF_M,
    )
    sim = SimThread(config)
    try:
        yield sim, port
    finally:
        sim.stop()


async def _until(what: str, sim: SimThread, cond: Any, wall_s: float = WAIT_WALL_S) -> None:
    """Await a condition on the vehicle without blocking the gRPC event loop."""
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        if cond():
            return
        await asyncio.sleep(0.05)
    sim.wait(what, cond, 0.0)  # fails with the vehicle's state in the message


async def _connect(port: int) -> Any:
    """Start the bundled mavsdk_server on a free gRPC port and wait for the vehicle."""
    from mavsdk_grpc import System

    drone = System(port=free_tcp_port())
    await drone.connect(system_address=f"udpin://127.0.0.1:{port}")

    async def connected() -> None:
        async for state in drone.core.connection_state():
            if state.is_connected:
                return

    await asyncio.wait_for(connected(), WAIT_WALL_S)
    return drone


def _stop(drone: Any) -> None:
    drone._stop_mavsdk_server()  # the package's own shutdown (also run by __del__ / atexit)


def test_mavsdk_grpc_takeoff_and_land(px4_sim: tuple[SimThread, int]) -> None:
    sim, port = px4_sim
    v = sim.vehicle

    async def fly() -> None:
        drone = await _connect(port)
        try:
            await _until("heartbeat", sim, lambda: v._last_gcs_heartbeat_s is not None)
            async for pos in drone.telemetry.position():
                assert abs(pos.latitude_deg - v.vehicle.home.lat_deg) < 1e-5
                assert abs(pos.longitude_deg - v.vehicle.home.lon_deg) < 1e-5
                break
            await drone.action.set_takeoff_altitude(TAKEOFF_M)
            await drone.action.arm()
            await _until("armed", sim, lambda: v.autopilot.armed)
            await drone.action.takeoff()
            await _until("take-off", sim, lambda: -v.vehicle.state.down_m > TAKEOFF_M - 0.5)
            await _until("hold after take-off", sim, lambda: v.mode is Mode.HOLD)
            async for in_air in drone.telemetry.in_air():
                assert in_air
                break
            await drone.action.land()
            await _until("landed and disarmed", sim, lambda: not v.autopilot.armed, 30.0)
            assert v.vehicle.state.on_ground
        finally:
            _stop(drone)

    asyncio.run(fly())


def test_mavsdk_grpc_geofence_mission_and_orbit(px4_sim: tuple[SimThread, int]) -> None:
    from mavsdk_grpc.action import OrbitYawBehavior
    from mavsdk_grpc.geofence import Circle, FenceType, GeofenceData, Point, Polygon
    from mavsdk_grpc.mission import MissionItem, MissionPlan

    sim, port = px4_sim
    v = sim.vehicle
    frame = v.vehicle.frame

    def latlon(north_m: float, east_m: float) -> tuple[float, float]:
        lat, lon, _ = frame.geodetic_from_ned(north_m, east_m, 0.0)
        return lat, lon

    def waypoint(north_m: float, east_m: float) -> MissionItem:
        nan = float("nan")
        return MissionItem(
            *latlon(north_m, east_m),
            TAKEOFF_M,  # relative altitude, m
            5.0,  # speed, m/s
            False,  # not fly-through: stop at the waypoint
            nan,  # gimbal pitch
            nan,  # gimbal yaw
            MissionItem.CameraAction.NONE,
            nan,  # loiter time, s
            nan,  # photo interval, s
            2.0,  # acceptance radius, m
            nan,  # yaw
            nan,  # photo distance, m
            MissionItem.VehicleAction.NONE,
        )

    async def fly() -> None:
        drone = await _connect(port)
        try:
            await _until("heartbeat", sim, lambda: v._last_gcs_heartbeat_s is not None)

            # Geofence: a 120 m square inclusion polygon and a small exclusion circle; read back.
            square = [Point(*latlon(n, e)) for n, e in ((-60, -60), (-60, 60), (60, 60), (60, -60))]
            await drone.geofence.upload_geofence(
                GeofenceData(
                    [Polygon(square, FenceType.INCLUSION)],
                    [Circle(Point(*latlon(40, -40)), 8.0, FenceType.EXCLUSION)],
                )
            )
            assert len(v.fence.plan.zones) == 2
            assert v.fence.allows(0.0, 0.0) and not v.fence.allows(40.0, -40.0)
            assert not v.fence.allows(70.0, 0.0)
            back = await drone.geofence.download_geofence()
            assert len(back.polygons) == 1 and len(back.polygons[0].points) == 4
            assert back.polygons[0].fence_type == FenceType.INCLUSION
            assert len(back.circles) == 1 and abs(back.circles[0].radius - 8.0) < 1e-3
            assert back.circles[0].fence_type == FenceType.EXCLUSION

            # Mission: two waypoints, uploaded, read back, flown; progress watched to the end.
            await drone.mission.upload_mission(MissionPlan([waypoint(20, 0), waypoint(20, 20)]))
            plan = await drone.mission.download_mission()
            assert len(plan.mission_items) == 2
            lat, lon = latlon(20, 20)
            assert abs(plan.mission_items[1].latitude_deg - lat) < 1e-6
            assert abs(plan.mission_items[1].longitude_deg - lon) < 1e-6
            await drone.action.arm()
            await _until("armed", sim, lambda: v.autopilot.armed)
            await drone.mission.start_mission()
            await _until("AUTO.MISSION", sim, lambda: v.mode is Mode.MISSION)
            deadline = time.monotonic() + 40.0
            while time.monotonic() < deadline and not await drone.mission.is_mission_finished():
                await asyncio.sleep(0.2)
            assert await drone.mission.is_mission_finished()
            async for progress in drone.mission.mission_progress():
                assert progress.total == 2 and progress.current == 2
                break
            s = v.vehicle.state
            assert math.hypot(s.north_m - 20, s.east_m - 20) < 2.5
            assert abs(-s.down_m - TAKEOFF_M) < 1.0

            # Orbit (PX4 MAV_CMD_DO_ORBIT): 8 m around a point 10 m east, at 2 m/s.
            lat, lon = latlon(20, 30)
            await drone.action.do_orbit(
                8.0,
                2.0,
                OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                lat,
                lon,
                v.vehicle.home.alt_m + TAKEOFF_M,
            )
            await _until("orbit", sim, lambda: v.mode is Mode.ORBIT)

            def radius_m() -> float:
                st = v.vehicle.state
                return math.hypot(st.north_m - 20, st.east_m - 30)

            await _until("on the circle", sim, lambda: abs(radius_m() - 8.0) < 0.5, 30.0)

            await drone.action.land()
            await _until("landed and disarmed", sim, lambda: not v.autopilot.armed, 30.0)
            assert v.vehicle.state.on_ground
        finally:
            _stop(drone)

    asyncio.run(fly())
