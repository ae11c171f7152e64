"""N simulated vehicles in one process, stepped together (lockstep) at a speed factor.

Each control tick (1/120 s of sim time) every vehicle runs its autopilot and physics and sends
the telemetry that is due; sockets are read every ``POLL_EVERY_TICKS`` ticks (one ``poll()`` over
all of them, then only the ready ones are read).

Between two reads the vehicles are independent (nothing reaches a vehicle but its datagrams), so
``run_for`` and ``run`` step a whole read window vehicle by vehicle (vehicle 1 both ticks, then
vehicle 2, ...) rather than tick by tick: every vehicle sees the same inputs at the same sim
times as in tick order, and its JSBSim state stays in the CPU cache for its second tick (16
FDMs do not fit in a core's L2; bench/flight_sim.py measures the whole against ca8665e).

With ``speed`` X > 0 the loop paces itself to X sim seconds per wall second (falling behind is
reported, never caught up in a burst); ``speed`` 0 runs as fast as the CPU allows. It waits
between windows and reads what arrives meanwhile at once, so a datagram acts from the next
window: at most one tick (1/120 s sim) later than when it waited between single ticks. Tests
drive ``step()`` / ``run_for()`` directly, in sim time.
"""

from __future__ import annotations

import math
import select
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TextIO

from flight_sim.autopilot import Autopilot
from flight_sim.fence import Fence
from flight_sim.flavours import Flavour
from flight_sim.mavlink_endpoint import EndpointConfig, MavlinkVehicle
from flight_sim.params import Params
from flight_sim.vehicle import CONTROL_DT_S, Geodetic, Vehicle, Wind

DEFAULT_BASE_PORT = 14540
DEFAULT_BIND_PORT = 14580
DEFAULT_SPACING_M = 10.0
# Sockets are read every POLL_EVERY_TICKS ticks (60 Hz sim time); the ticks between two reads are
# one window (see the module docstring).
POLL_EVERY_TICKS = 2
MAX_LAG_S = 0.5
# Link-loss failsafe defaults, in WALL seconds: a ground station or controller heartbeats and
# streams setpoints on the wall clock whatever the simulator's speed, so the default timeouts are
# these times the speed in sim seconds (at --speed 0, unpaced, they are taken as sim seconds).
# Explicit --gcs-timeout-s / --offboard-timeout-s (and the parameters) are sim seconds.
DEFAULT_GCS_TIMEOUT_WALL_S = 5.0
DEFAULT_OFFBOARD_TIMEOUT_WALL_S = 1.0


@dataclass
class SimConfig:
    """Everything ``uavctl sim`` / ``python -m flight_sim`` can set."""

    vehicles: int = 1
    speed: float = 1.0
    homes: list[Geodetic] = field(default_factory=lambda: [Geodetic(47.397742, 8.545594, 488.0)])
    spacing_m: float = DEFAULT_SPACING_M
    airborne_alt_m: float | None = None
    wind: Wind = field(default_factory=Wind)
    flavour: Flavour = Flavour.PX4
    signing_key: bytes | None = None
    target_host: str = "127.0.0.1"
    base_port: int = DEFAULT_BASE_PORT  # 0: no default destination (reply to senders only)
    bind_port: int = DEFAULT_BIND_PORT  # 0: ephemeral ports
    gcs_port: int | None = None
    gcs_port_per_vehicle: bool = False  # vehicle k streams to gcs_port + k - 1
    fence_origin: tuple[float, float] | None = None  # lat_deg, lon_deg of the south-west corner
    fence_size_m: tuple[float, float] | None = None  # east_m, north_m
    alt_band_m: tuple[float, float] | None = None  # min, max above home
    offboard_timeout_s: float | None = None  # sim s; None: DEFAULT_OFFBOARD_TIMEOUT_WALL_S x speed
    gcs_timeout_s: float | None = None  # sim s; None: DEFAULT_GCS_TIMEOUT_WALL_S x speed
    gcs_loss_action: int = 1
    takeoff_alt_m: float = 2.5
    seed: int = 1
    # System id of the first vehicle; vehicle k (1-based in this process) is first + k - 1. A
    # fleet split over several processes gives each its block, so ids stay unique fleet-wide.
    first_system_id: int = 1


def failsafe_timeouts_s(config: SimConfig) -> tuple[float, float]:
    """(GCS-loss, offboard-loss) timeouts in sim seconds: the given ones, or the wall-second
    defaults scaled by the speed."""
    scale = config.speed if config.speed > 0.0 else 1.0
    gcs_s = config.gcs_timeout_s
    offboard_s = config.offboard_timeout_s
    return (
        gcs_s if gcs_s is not None else DEFAULT_GCS_TIMEOUT_WALL_S * scale,
        offboard_s if offboard_s is not None else DEFAULT_OFFBOARD_TIMEOUT_WALL_S * scale,
    )


def describe_failsafes(config: SimConfig) -> str:
    """One line saying what the failsafe timeouts mean at this speed (printed at start)."""
    gcs_s, offboard_s = failsafe_timeouts_s(config)
    if config.speed > 0.0:
        return (
            f"failsafes: GCS heartbeat loss after {gcs_s:g} sim s (= {gcs_s / config.speed:g} "
            f"wall s at speed {config.speed:g}), offboard setpoint loss after {offboard_s:g} sim s "
            f"(= {offboard_s / config.speed:g} wall s)"
        )
    return (
        f"failsafes: GCS heartbeat loss after {gcs_s:g} sim s, offboard setpoint loss after "
        f"{offboard_s:g} sim s (unpaced: no wall-clock meaning)"
    )


def vehicle_homes(config: SimConfig) -> list[Geodetic]:
    """One home per vehicle: the given ones, or a grid around a single home.

    Grid: ``ceil(sqrt(N))`` columns; vehicle k (1-based) sits ``(k-1) // cols * spacing`` m north
    and ``(k-1) % cols * spacing`` m east of the given home, at the same altitude."""
    n = config.vehicles
    if len(config.homes) == n:
        return list(config.homes)
    if len(config.homes) != 1:
        raise ValueError(
            f"--home given {len(config.homes)} times for {n} vehicles: give it once or once per "
            "vehicle"
        )
    from flight_sim.geodesy import LocalFrame

    base = config.homes[0]
    frame = LocalFrame(base.lat_deg, base.lon_deg, base.alt_m)
    cols = max(1, math.ceil(math.sqrt(n)))
    homes = []
    for i in range(n):
        lat_deg, lon_deg, _ = frame.geodetic_from_ned(
            (i // cols) * config.spacing_m, (i % cols) * config.spacing_m, 0.0
        )
        homes.append(Geodetic(lat_deg, lon_deg, base.alt_m))
    return homes


def _fence_for(config: SimConfig, vehicle: Vehicle) -> Fence | None:
    if config.fence_origin is None and config.alt_band_m is None:
        return None
    north_min = east_min = -math.inf
    north_max = east_max = math.inf
    if config.fence_origin is not None:
        size_east_m, size_north_m = config.fence_size_m or (0.0, 0.0)
        north_min, east_min, _ = vehicle.frame.ned_from_geodetic(
            config.fence_origin[0], config.fence_origin[1], vehicle.home.alt_m
        )
        north_max, east_max = north_min + size_north_m, east_min + size_east_m
    alt_min, alt_max = config.alt_band_m or (-math.inf, math.inf)
    return Fence(north_min, north_max, east_min, east_max, alt_min, alt_max)


class Runner:
    """Owns the vehicles and their endpoints; ``close()`` releases the sockets."""

    def __init__(self, config: SimConfig) -> None:
        if config.vehicles < 1:
            raise ValueError(f"--vehicles must be at least 1, got {config.vehicles}")
        last_id = config.first_system_id + config.vehicles - 1
        if config.first_system_id < 1 or last_id > 255:
            raise ValueError(
                f"--first-system-id {config.first_system_id} with --vehicles {config.vehicles}: "
                f"system ids {config.first_system_id}..{last_id} must lie in 1..255"
            )
        self.config = config
        self.vehicles: list[MavlinkVehicle] = []
        try:
            for i, home in enumerate(vehicle_homes(config)):
                self.vehicles.append(self._make_vehicle(i, home))
        except BaseException:
            self.close()
            raise
        self.sim_time_s = 0.0
        self._tick = 0
        self._socks = [v.sock for v in self.vehicles]
        self._by_fd = {v.fileno(): v for v in self.vehicles}
        # One poll() system call finds the sockets with datagrams waiting (instead of a
        # recvfrom() that fails on every idle socket, 16 of them 60 times a sim second).
        self._poller = select.poll()
        for fd in self._by_fd:
            self._poller.register(fd, select.POLLIN | select.POLLERR)

    def _make_vehicle(self, index: int, home: Geodetic) -> MavlinkVehicle:
        """Vehicle ``index`` (0-based in this process): ports offset by the index, system id and
        turbulence seed by the fleet-wide id (the same vehicle flies alike however split)."""
        c = self.config
        system_id = c.first_system_id + index
        vehicle = Vehicle(
            home, airborne_alt_m=c.airborne_alt_m, wind=c.wind, seed=c.seed + system_id - 1
        )
        targets: list[tuple[str, int]] = []
        if c.base_port:
            targets.append((c.target_host, c.base_port + index))
        if c.gcs_port:
            offset = index if c.gcs_port_per_vehicle else 0
            targets.append((c.target_host, c.gcs_port + offset))
        endpoint = EndpointConfig(
            system_id=system_id,
            bind_port=c.bind_port + index if c.bind_port else 0,
            targets=targets,
            flavour=c.flavour,
            signing_key=c.signing_key,
            fence=_fence_for(c, vehicle),
        )
        gcs_timeout_s, offboard_timeout_s = failsafe_timeouts_s(c)
        params = Params(
            takeoff_alt_m=c.takeoff_alt_m,
            offboard_loss_timeout_s=offboard_timeout_s,
            gcs_loss_timeout_s=gcs_timeout_s,
            gcs_loss_action=c.gcs_loss_action,
        )
        return MavlinkVehicle(vehicle, endpoint, Autopilot(), params)

    def close(self) -> None:
        for v in self.vehicles:
            v.close()

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def poll_inputs(self) -> None:
        """Read and handle every datagram waiting on any vehicle's socket."""
        by_fd = self._by_fd
        for fd, _ in self._poller.poll(0):
            by_fd[fd].poll_input()

    def step(self) -> None:
        """One lockstep tick of every vehicle."""
        if self._tick % POLL_EVERY_TICKS == 0:
            self.poll_inputs()
        self._tick += 1
        for v in self.vehicles:
            v.step()
        self.sim_time_s += CONTROL_DT_S

    def step_window(self) -> None:
        """``POLL_EVERY_TICKS`` ticks from a read, vehicle by vehicle (the same as that many
        ``step()`` calls for every vehicle, see the module docstring). Call it at a read tick
        (``ticks_to_window() == 0``)."""
        self.poll_inputs()
        for v in self.vehicles:
            step = v.step
            for _ in range(POLL_EVERY_TICKS):
                step()
        self._tick += POLL_EVERY_TICKS
        for _ in range(POLL_EVERY_TICKS):
            self.sim_time_s += CONTROL_DT_S  # the same float sums as tick by tick

    def ticks_to_window(self) -> int:
        """Single ticks left before the next read tick (0: a window can start now)."""
        return -self._tick % POLL_EVERY_TICKS

    def step_ticks(self, ticks: int) -> None:
        """``ticks`` lockstep ticks, whole windows where they fit."""
        while ticks > 0 and self.ticks_to_window():
            self.step()
            ticks -= 1
        while ticks >= POLL_EVERY_TICKS:
            self.step_window()
            ticks -= POLL_EVERY_TICKS
        for _ in range(ticks):
            self.step()

    def run_for(self, sim_seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Step unpaced for up to ``sim_seconds``; stop early (returning True) when ``until()``
        (checked after every tick)."""
        ticks = round(sim_seconds / CONTROL_DT_S)
        if until is None:
            self.step_ticks(ticks)
            return True
        for _ in range(ticks):
            self.step()
            if until():
                return True
        return False

    def _wait(self, seconds: float) -> None:
        """Sleep, but read any datagram that arrives meanwhile."""
        ready, _, _ = select.select(self._socks, [], [], seconds)
        for sock in ready:
            self._by_fd[sock.fileno()].poll_input()

    def run(
        self,
        duration_s: float | None = None,
        stop: threading.Event | None = None,
        on_ready: Callable[[], None] | None = None,
        status_interval_s: float = 0.0,
        status_out: TextIO = sys.stderr,
    ) -> None:
        """Run paced at ``config.speed`` until ``duration_s`` sim seconds or ``stop`` is set."""
        speed = self.config.speed
        self.step()
        if on_ready is not None:
            on_ready()
        wall0 = time.monotonic()
        sim0 = self.sim_time_s
        next_status = wall0 + status_interval_s
        status_wall0, status_sim0 = wall0, sim0
        # The tick at which sim time reaches duration_s (as "step while below it" would stop).
        end_tick = None
        if duration_s is not None:
            left = (duration_s - 1e-9 - self.sim_time_s) / CONTROL_DT_S
            end_tick = self._tick + max(0, math.ceil(left - 1e-6))
        while (stop is None or not stop.is_set()) and (end_tick is None or self._tick < end_tick):
            if self.ticks_to_window() == 0 and (
                end_tick is None or end_tick - self._tick >= POLL_EVERY_TICKS
            ):
                self.step_window()
            else:
                self.step()
            now = time.monotonic()
            if speed > 0.0:
                ahead_s = wall0 + (self.sim_time_s - sim0) / speed - now
                if ahead_s > 0.002:
                    self._wait(ahead_s)
                elif ahead_s < -MAX_LAG_S:
                    wall0, sim0 = now, self.sim_time_s  # fell behind: re-anchor, no burst
            if status_interval_s > 0.0 and now >= next_status:
                rate = (self.sim_time_s - status_sim0) / max(now - status_wall0, 1e-9)
                status_wall0, status_sim0 = now, self.sim_time_s
                next_status = now + status_interval_s
                self.print_status(rate, status_out)

    def print_status(self, rate: float, out: TextIO) -> None:
        for v in self.vehicles:
            s = v.vehicle.state
            c = v.counters
            print(
                f"sim {self.sim_time_s:8.1f}s x{rate:6.1f} | sys {v.system_id:3d} "
                f"{v.mode.value:8s} {'ARMED' if v.autopilot.armed else 'disarmed':8s} "
                f"N {s.north_m:8.1f} E {s.east_m:8.1f} alt {-s.down_m:6.1f} m "
                f"| rx {c.messages} dropped {c.malformed + c.bad_signature + c.wrong_target}"
                f"{' FAILED' if v.failed else ''}",
                file=out,
            )
        out.flush()
