"""Real third-party ground software flying a flight_sim vehicle over loopback UDP.

The simulator runs in a background thread, paced faster than real time; the client is the real
program (MAVProxy as a child process fed commands on stdin). Assertions read the vehicle's own
state from the runner, so they do not depend on how the client prints things. Every wait has a
wall-clock deadline, and the whole flight stays well under 60 s on a loaded machine.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from flight_sim.flavours import Flavour
from flight_sim.mavlink_endpoint import MavlinkVehicle
from flight_sim.modes import Mode
from flight_sim.runner import Runner, SimConfig
from tests.ports import free_udp_port

# Sim seconds per wall second: the flight below is ~45 sim s, so ~11 s of wall time.
SPEED = 4.0
TAKEOFF_M = 10.0
HOP_NORTH_M, HOP_EAST_M = 20.0, 15.0
HOLD_TOLERANCE_M = 0.5
WAIT_WALL_S = 20.0


class SimThread:
    """A Runner paced at SPEED in a background thread; ``stop()`` joins it."""

    def __init__(self, config: SimConfig) -> None:
        self.runner = Runner(config)
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(
            target=self.runner.run,
            kwargs={"stop": self._stop, "on_ready": self._ready.set},
            daemon=True,
        )
        self._thread.start()
        assert self._ready.wait(10.0), "simulator did not start"

    @property
    def vehicle(self) -> MavlinkVehicle:
        return self.runner.vehicles[0]

    def wait(self, what: str, cond: Callable[[], bool], wall_s: float = WAIT_WALL_S) -> None:
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            if cond():
                return
            time.sleep(0.02)
        v = self.vehicle
        s = v.vehicle.state
        pytest.fail(
            f"{what}: not reached in {wall_s} wall s (sim {self.runner.sim_time_s:.1f} s, "
            f"mode {v.mode}, armed {v.autopilot.armed}, NED {s.north_m:.2f} {s.east_m:.2f} "
            f"{s.down_m:.2f})"
        )

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10.0)
        self.runner.close()


@pytest.fixture
def ardupilot_sim() -> Iterator[tuple[SimThread, int]]:
    port = free_udp_port()
    config = SimConfig(
        vehicles=1,
        speed=SPEED,
        flavour=Flavour.ARDUPILOT,
        base_port=port,  # the vehicle streams to the client's udpin port, as SITL does
        bind_port=0,
        # MAVProxy heartbeats at 1 Hz wall = every SPEED sim seconds; keep the link-loss
        # failsafe well clear of that.
        gcs_timeout_s=60.0,
    )
    sim = SimThread(config)
    try:
        yield sim, port
    finally:
        sim.stop()


@pytest.mark.skipif(
    importlib.util.find_spec("MAVProxy") is None,
    reason="MAVProxy is not installed (pip install MAVProxy; it is in the test extra)",
)
def test_mavproxy_guided_takeoff_fly_hold_land(
    ardupilot_sim: tuple[SimThread, int], tmp_path: Path
) -> None:
    sim, port = ardupilot_sim
    v = sim.vehicle
    log = open(tmp_path / "mavproxy.out", "w+b")  # noqa: SIM115 (closed in finally)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "MAVProxy.mavproxy",
            f"--master=udpin:127.0.0.1:{port}",
            "--default-modules=arm,mode,cmdlong",
            "--no-state",
            "--source-system=255",
        ],
        stdin=subprocess.PIPE,
        stdout=log,
        stderr=subprocess.STDOUT,
        cwd=tmp_path,
        env=dict(os.environ, TERM="dumb"),
    )
    assert proc.stdin is not None

    def send(line: str) -> None:
        proc.stdin.write((line + "\n").encode())
        proc.stdin.flush()

    def output() -> str:
        log.flush()
        return (tmp_path / "mavproxy.out").read_text(errors="replace")

    try:
        # Connected both ways: MAVProxy's heartbeats reach the vehicle, and it saw ours.
        sim.wait("MAVProxy heartbeat", lambda: v._last_gcs_heartbeat_s is not None, 40.0)
        deadline = time.monotonic() + WAIT_WALL_S
        while "Detected vehicle" not in output() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert "Detected vehicle" in output(), output()[-2000:]

        # Sees position: MAVProxy's own view of GLOBAL_POSITION_INT matches the vehicle.
        home = v.vehicle.home
        deadline = time.monotonic() + WAIT_WALL_S
        while time.monotonic() < deadline:
            send("status GLOBAL_POSITION_INT")
            time.sleep(0.5)
            if f"lat : {int(home.lat_deg * 1e7)}"[:14] in output():
                break
        assert f"lat : {int(home.lat_deg * 1e7)}"[:14] in output(), output()[-2000:]

        send("mode GUIDED")
        sim.wait("mode GUIDED", lambda: v.mode is Mode.GUIDED)
        send("arm throttle")
        sim.wait("armed", lambda: v.autopilot.armed)
        send(f"takeoff {TAKEOFF_M:g}")
        sim.wait("take-off", lambda: -v.vehicle.state.down_m > TAKEOFF_M - 0.5)

        lat_deg, lon_deg, _ = v.vehicle.frame.geodetic_from_ned(HOP_NORTH_M, HOP_EAST_M, 0.0)
        # MAVProxy's default flytoframe is AboveHome: DO_REPOSITION in GLOBAL_RELATIVE_ALT_INT.
        send(f"guided {lat_deg:.7f} {lon_deg:.7f} {TAKEOFF_M:g}")
        goal = (HOP_NORTH_M, HOP_EAST_M, -TAKEOFF_M)

        def error_m() -> float:
            s = v.vehicle.state
            return math.dist((s.north_m, s.east_m, s.down_m), goal)

        sim.wait("arrival", lambda: error_m() < HOLD_TOLERANCE_M)
        # Hold: sample for 3 sim seconds.
        t_end = sim.runner.sim_time_s + 3.0
        worst_m = 0.0
        deadline = time.monotonic() + WAIT_WALL_S
        while sim.runner.sim_time_s < t_end and time.monotonic() < deadline:
            worst_m = max(worst_m, error_m())
            time.sleep(0.01)
        assert sim.runner.sim_time_s >= t_end
        assert worst_m < HOLD_TOLERANCE_M

        send("mode LAND")
        sim.wait("mode LAND", lambda: v.mode is Mode.LAND)
        sim.wait("landed and disarmed", lambda: not v.autopilot.armed, 30.0)
        s = v.vehicle.state
        assert s.on_ground
        assert math.hypot(s.north_m - HOP_NORTH_M, s.east_m - HOP_EAST_M) < 1.0
    finally:
        with contextlib.suppress(OSError):
            send("exit")
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
        log.close()


def _mavsdk_missing() -> bool:
    return importlib.util.find_spec("mavsdk") is None


@pytest.fixture
def px4_sim() -> Iterator[tuple[SimThread, int]]:
    port = free_udp_port()
    config = SimConfig(
        vehicles=1,
        speed=SPEED,
        flavour=Flavour.PX4,
        base_port=port,
        bind_port=0,
        gcs_timeout_s=60.0,  # MAVSDK heartbeats at 1 Hz wall = every SPEED sim seconds
        takeoff_alt_m=TAKEOFF_M,
    )
    sim = SimThread(config)
    try:
        yield sim, port
    finally:
        sim.stop()


@pytest.mark.skipif(_mavsdk_missing(), reason="mavsdk (4.x, native binding) is not installed")
def test_mavsdk_offboard_takeoff_fly_hold_land(px4_sim: tuple[SimThread, int]) -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, PositionNedYaw
    from mavsdk.plugins.telemetry import Telemetry

    sim, port = px4_sim
    v = sim.vehicle
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        deadline = time.monotonic() + WAIT_WALL_S
        systems = []
        while not systems and time.monotonic() < deadline:
            systems = sdk.get_systems()
            time.sleep(0.1)
        assert systems, "MAVSDK discovered no system"
        system = systems[0]
        action, offboard, telemetry = Action(system), Offboard(system), Telemetry(system)
        sim.wait("MAVSDK heartbeat", lambda: v._last_gcs_heartbeat_s is not None)
        # Sees position.
        pos = telemetry.position()
        assert abs(pos.latitude_deg - v.vehicle.home.lat_deg) < 1e-5
        assert abs(pos.longitude_deg - v.vehicle.home.lon_deg) < 1e-5

        action.arm()
        sim.wait("armed", lambda: v.autopilot.armed)
        action.takeoff()
        sim.wait("take-off", lambda: -v.vehicle.state.down_m > TAKEOFF_M - 0.5)
        sim.wait("hold after take-off", lambda: v.mode is Mode.HOLD)

        goal = PositionNedYaw(HOP_NORTH_M, HOP_EAST_M, -TAKEOFF_M, 0.0)
        offboard.set_position_ned(goal)  # PX4 needs a setpoint before OFFBOARD
        offboard.start()
        sim.wait("offboard", lambda: v.mode is Mode.OFFBOARD)

        def error_m() -> float:
            s = v.vehicle.state
            return math.dist((s.north_m, s.east_m, s.down_m), (HOP_NORTH_M, HOP_EAST_M, -TAKEOFF_M))

        sim.wait("arrival", lambda: error_m() < HOLD_TOLERANCE_M)
        t_end = sim.runner.sim_time_s + 3.0
        worst_m = 0.0
        deadline = time.monotonic() + WAIT_WALL_S
        while sim.runner.sim_time_s < t_end and time.monotonic() < deadline:
            worst_m = max(worst_m, error_m())
            time.sleep(0.01)
        assert sim.runner.sim_time_s >= t_end
        assert worst_m < HOLD_TOLERANCE_M
        assert v.mode is Mode.OFFBOARD

        offboard.stop()
        action.land()
        sim.wait("landed and disarmed", lambda: not v.autopilot.armed, 30.0)
        assert v.vehicle.state.on_ground
    finally:
        sdk.destroy()


@pytest.mark.skipif(_mavsdk_missing(), reason="mavsdk (4.x, native binding) is not installed")
def test_mavsdk_mission_geofence_and_orbit(px4_sim: tuple[SimThread, int]) -> None:
    """MAVSDK's Mission, Geofence and Action.do_orbit flows: what issue 16 found failing."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action, OrbitYawBehavior
    from mavsdk.plugins.geofence import Circle, FenceType, Geofence, GeofenceData, Point, Polygon
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan

    sim, port = px4_sim
    v = sim.vehicle
    frame = v.vehicle.frame

    def latlon(north_m: float, east_m: float) -> tuple[float, float]:
        lat, lon, _ = frame.geodetic_from_ned(north_m, east_m, 0.0)
        return lat, lon

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        deadline = time.monotonic() + WAIT_WALL_S
        systems = []
        while not systems and time.monotonic() < deadline:
            systems = sdk.get_systems()
            time.sleep(0.1)
        assert systems, "MAVSDK discovered no system"
        system = systems[0]
        action, mission, geofence = Action(system), Mission(system), Geofence(system)
        sim.wait("MAVSDK heartbeat", lambda: v._last_gcs_heartbeat_s is not None)

        # Geofence: a 60 m square inclusion polygon and a small exclusion circle; read back.
        square = [Point(*latlon(n, e)) for n, e in ((-60, -60), (-60, 60), (60, 60), (60, -60))]
        data = GeofenceData(
            polygons=[Polygon(square, FenceType.INCLUSION)],
            circles=[Circle(Point(*latlon(40, -40)), 8.0, FenceType.EXCLUSION)],
        )
        geofence.upload_geofence(data)
        assert len(v.fence.plan.zones) == 2
        assert v.fence.allows(0.0, 0.0) and not v.fence.allows(40.0, -40.0)
        assert not v.fence.allows(70.0, 0.0)
        back = geofence.download_geofence()
        assert len(back.polygons) == 1 and len(back.polygons[0].points) == 4
        assert len(back.circles) == 1 and abs(back.circles[0].radius - 8.0) < 1e-3

        # Mission: two waypoints, then MAVSDK watches progress to the end.
        items = [
            MissionItem(*latlon(20, 0), TAKEOFF_M, 5.0, False, acceptance_radius_m=2.0),
            MissionItem(*latlon(20, 20), TAKEOFF_M, 5.0, False, acceptance_radius_m=2.0),
        ]
        mission.upload_mission(MissionPlan(items))
        assert len(mission.download_mission().mission_items) == 2
        action.arm()
        sim.wait("armed", lambda: v.autopilot.armed)
        mission.start_mission()
        sim.wait("AUTO.MISSION", lambda: v.mode is Mode.MISSION)
        deadline = time.monotonic() + 40.0
        while not mission.is_mission_finished() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert mission.is_mission_finished()
        progress = mission.mission_progress()
        assert progress.total == 2
        s = v.vehicle.state
        assert math.hypot(s.north_m - 20, s.east_m - 20) < 2.5
        assert abs(-s.down_m - TAKEOFF_M) < 1.0

        # Orbit (PX4): 8 m around a point 10 m east, at 2 m/s.
        lat, lon = latlon(20, 30)
        action.do_orbit(8.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat, lon,
                        v.vehicle.home.alt_m + TAKEOFF_M)  # fmt: skip
        sim.wait("orbit", lambda: v.mode is Mode.ORBIT)

        def radius_m() -> float:
            st = v.vehicle.state
            return math.hypot(st.north_m - 20, st.east_m - 30)

        sim.wait("on the circle", lambda: abs(radius_m() - 8.0) < 0.5, 30.0)

        action.return_to_launch()
        sim.wait("landed at home", lambda: not v.autopilot.armed, 60.0)
        s = v.vehicle.state
        assert math.hypot(s.north_m, s.east_m) < 1.5
    finally:
        sdk.destroy()


class MavProxy:
    """MAVProxy as a child process fed commands on stdin; its output goes to a file."""

    def __init__(
        self, port: int, tmp_path: Path, modules: str, state: tuple[str, ...] = ("--no-state",)
    ) -> None:
        self._path = tmp_path / "mavproxy.out"
        self._log = open(self._path, "w+b")  # noqa: SIM115 (closed in close())
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "MAVProxy.mavproxy",
                f"--master=udpin:127.0.0.1:{port}",
                f"--default-modules={modules}",
                *state,
                "--source-system=255",
            ],
            stdin=subprocess.PIPE,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            cwd=tmp_path,
            env=dict(os.environ, TERM="dumb"),
        )

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()

    def output(self) -> str:
        self._log.flush()
        return self._path.read_text(errors="replace")

    def wait_output(self, text: str, wall_s: float = WAIT_WALL_S) -> None:
        deadline = time.monotonic() + wall_s
        while text not in self.output() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert text in self.output(), self.output()[-2000:]

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.send("exit")
        try:
            self.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5.0)
        self._log.close()


def _wpl_line(seq: int, frame: int, cmd: int, p: tuple[float, ...], lat: float, lon: float,
              alt: float) -> str:  # fmt: skip
    params = "\t".join(f"{x:.6f}" for x in p)
    return f"{seq}\t0\t{frame}\t{cmd}\t{params}\t{lat:.8f}\t{lon:.8f}\t{alt:.6f}\t1"


@pytest.mark.skipif(
    importlib.util.find_spec("MAVProxy") is None,
    reason="MAVProxy is not installed (pip install MAVProxy; it is in the test extra)",
)
def test_mavproxy_wp_load_and_fence_load(
    ardupilot_sim: tuple[SimThread, int], tmp_path: Path
) -> None:
    from pymavlink import mavutil

    M = mavutil.mavlink
    sim, port = ardupilot_sim
    v = sim.vehicle
    frame = v.vehicle.frame
    home = v.vehicle.home

    def latlon(north_m: float, east_m: float) -> tuple[float, float]:
        lat, lon, _ = frame.geodetic_from_ned(north_m, east_m, 0.0)
        return lat, lon

    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    wp_lines = [
        "QGC WPL 110",
        _wpl_line(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), home.lat_deg,
                  home.lon_deg, home.alt_m),  # ArduPilot's item 0: home
        _wpl_line(1, rel, M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0), 0, 0, TAKEOFF_M),
        _wpl_line(2, rel, M.MAV_CMD_NAV_WAYPOINT, (0, 2, 0, 0), *latlon(15, 10), TAKEOFF_M),
        _wpl_line(3, rel, M.MAV_CMD_NAV_LAND, (0, 0, 0, 0), *latlon(15, 10), 0),
    ]  # fmt: skip
    (tmp_path / "mission.txt").write_text("\n".join(wp_lines) + "\n")
    vertex = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    corners = ((-50, -50), (-50, 50), (50, 50), (50, -50))
    fence_lines = ["QGC WPL 110"] + [
        _wpl_line(i, M.MAV_FRAME_GLOBAL, vertex, (4, 0, 0, 0), *latlon(n, e), 0)
        for i, (n, e) in enumerate(corners)
    ]
    fence_lines.append(
        _wpl_line(4, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, (6, 0, 0, 0),
                  *latlon(-30, 30), 0)
    )  # fmt: skip
    (tmp_path / "fence.txt").write_text("\n".join(fence_lines) + "\n")

    mp = MavProxy(port, tmp_path, "arm,mode,cmdlong,wp,fence")
    try:
        sim.wait("MAVProxy heartbeat", lambda: v._last_gcs_heartbeat_s is not None, 40.0)
        mp.wait_output("Detected vehicle")
        mp.send("fence load fence.txt")
        sim.wait("fence stored", lambda: len(v.fence.plan.zones) == 2)
        assert v.fence.allows(0.0, 0.0) and not v.fence.allows(-30.0, 30.0)
        assert not v.fence.allows(0.0, 60.0)
        mp.send("wp load mission.txt")
        sim.wait("mission stored", lambda: len(v.missions.mission) == 4)
        mp.wait_output("Sent all 4 waypoints")
        # Download: MAVProxy reads the plan back and prints one line per item.
        mp.send("wp list")
        mp.wait_output("Requesting 4 waypoints")

        def listed() -> list[int]:
            text = mp.output().split("Requesting 4 waypoints", 1)[1]
            return [int(m.group(1)) for m in re.finditer(r"^(\d+) (\d+) \S+ \S+", text, re.M)]

        deadline = time.monotonic() + WAIT_WALL_S
        while len(listed()) < 4 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert listed() == [int(w.split("\t")[3]) for w in wp_lines[1:]], mp.output()[-1500:]

        mp.send("mode AUTO")
        sim.wait("AUTO", lambda: v.mode is Mode.MISSION)
        mp.send("arm throttle")
        sim.wait("armed", lambda: v.autopilot.armed)
        sim.wait("landed after the mission", lambda: v.navigator.finished and not v.autopilot.armed,
                 60.0)  # fmt: skip
        s = v.vehicle.state
        assert s.on_ground and math.hypot(s.north_m - 15, s.east_m - 10) < 1.5
    finally:
        mp.close()


@pytest.mark.skipif(
    importlib.util.find_spec("MAVProxy") is None,
    reason="MAVProxy is not installed (pip install MAVProxy; it is in the test extra)",
)
def test_gcs_port_lets_mavproxy_watch_vehicles_live_while_a_controller_flies_them(
    tmp_path: Path,
) -> None:
    """``--gcs-port``: every vehicle also streams to a ground station's port. MAVProxy listens
    there (recording a tlog) while a separate controller link flies vehicle 2 offboard; the
    ground station must see both vehicles, and vehicle 2 moving, while it happens."""
    from pymavlink import mavutil

    from tests.flight_sim.mavclient import Client

    M = mavutil.mavlink
    gcs_port = free_udp_port()
    config = SimConfig(
        vehicles=2, speed=SPEED, flavour=Flavour.PX4, base_port=0, bind_port=0,
        gcs_port=gcs_port, gcs_timeout_s=60.0, airborne_alt_m=10.0,
    )  # fmt: skip
    sim = SimThread(config)
    controller = Client()
    mp = MavProxy(gcs_port, tmp_path, "link", state=("--logfile=gcs.tlog",))
    try:
        v2 = sim.runner.vehicles[1]
        mp.wait_output("Detected vehicle 1:1")
        mp.wait_output("Detected vehicle 2:1")
        # The controller flies vehicle 2 over its own link (as `uavctl run` does on 14541).
        mask = 0b0000_1111_1111_1000  # position only (velocity, acceleration, yaw rate ignored)
        goal = (25.0, -15.0, -10.0)

        def push() -> None:
            controller.send(
                controller.mav.set_position_target_local_ned_encode(
                    0, 2, 1, M.MAV_FRAME_LOCAL_NED, mask, *goal, 0, 0, 0, 0, 0, 0, 0, 0
                ),
                v2.address,
            )
            controller.drain()

        push()
        time.sleep(0.2)
        controller.send(
            controller.mav.command_long_encode(2, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0),
            v2.address,
        )
        deadline = time.monotonic() + WAIT_WALL_S
        t_moving = None
        while time.monotonic() < deadline:
            push()
            s = v2.vehicle.state
            if t_moving is None and math.hypot(s.north_m, s.east_m) > 5.0:
                t_moving = time.time()
            if math.dist((s.north_m, s.east_m, s.down_m), goal) < 0.5:
                break
            time.sleep(0.05)
        assert v2.mode is Mode.OFFBOARD
        assert math.dist((s.north_m, s.east_m, s.down_m), goal) < 0.5
        t_arrived = time.time()
        time.sleep(1.0)
    finally:
        mp.close()
        controller.close()
        sim.stop()
    # What the ground station recorded, with its own receive timestamps.
    log = mavutil.mavlink_connection(str(tmp_path / "gcs.tlog"))
    seen: dict[int, list[tuple[float, float, float]]] = {1: [], 2: []}
    frame = v2.vehicle.frame
    while (msg := log.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        if msg.get_srcSystem() in seen:
            n, e, _ = frame.ned_from_geodetic(msg.lat * 1e-7, msg.lon * 1e-7, 0.0)
            seen[msg.get_srcSystem()].append((msg._timestamp, n, e))
    assert len(seen[1]) > 20 and len(seen[2]) > 20
    moving = [t for t, n, e in seen[2] if 5.0 < math.hypot(n, e) < 20.0]
    assert moving, "the ground station never saw vehicle 2 under way"
    # Seen live: while the vehicle was between 5 m out and arrival, not afterwards.
    assert t_moving is not None and t_moving - 1.0 <= min(moving) <= t_arrived + 0.5
    _, last_n, last_e = seen[2][-1]
    assert math.hypot(last_n - goal[0], last_e - goal[1]) < 1.5
