"""Launching `python -m flight_sim` for the demo, the tests and the benchmarks.

Free UDP ports, the simulator's command line (homes from a scenario's launch points, failsafe
timeouts scaled with the speed factor) and the process (wait for READY, always stop it). The
simulator is a separate process that never imports uavctl; they meet over MAVLink on UDP.

A fleet larger than one process runs well (one Python thread steps every vehicle of a process,
~16 per core) is split by `fleet_layout` over several processes, with one port layout for all:

    vehicle i of the fleet (0-based) = system id i + 1, telemetry to controller port BASE + i,
    in process p, which holds the contiguous block FIRST_p .. FIRST_p + COUNT_p − 1

so the controller's `udpin:127.0.0.1:BASE+i` URL of vehicle i does not depend on the split;
`running_fleet` starts every process (in parallel, each waits for READY) and stops them all.
"""

from __future__ import annotations

import math
import random
import select
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

# Failsafe timeouts are sim seconds: at 20× the 1 Hz wall GCS heartbeat is 20 sim s apart and the
# 20 Hz wall setpoint stream 1 sim s apart, so both are raised well above those gaps.
GCS_TIMEOUT_PER_SPEED_S = 6.0
OFFBOARD_TIMEOUT_PER_SPEED_S = 1.5
MIN_GCS_TIMEOUT_S = 5.0
MIN_OFFBOARD_TIMEOUT_S = 1.0
READY_TIMEOUT_S = 60.0
SIM_STOP_TIMEOUT_S = 10.0
SIM_DURATION_S = 100_000.0  # sim s; the demo stops it itself
# Vehicles one flight_sim process steps at real time with room to spare on one core of a 2-core
# machine (bench/flight_sim.py: 16 in one process run at ~15-25× when the machine is loaded).
VEHICLES_PER_PROCESS = 16
MAX_SYSTEM_ID = 255


EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
LOWEST_BLOCK_PORT = 10_000  # below: well-known and registered services


def ephemeral_port_range() -> tuple[int, int] | None:
    """The kernel's range for ephemeral ports (Linux), None where it cannot be read."""
    try:
        low, high = (int(v) for v in EPHEMERAL_RANGE_FILE.read_text().split())
    except (OSError, ValueError):
        return None
    return low, high


def free_consecutive_udp_ports(count: int, host: str = "127.0.0.1") -> int:
    """A base port such that base..base+count−1 are free on `host` right now.

    The block is drawn below the kernel's ephemeral range where that is known: the vehicles (and
    any other process) bind ephemeral ports after this returns and before the controller binds
    the block, and one of them landing inside it aborted a 64-vehicle run ("Address already in
    use"). Elsewhere, a block starting at a port the kernel hands out."""
    ephemeral = ephemeral_port_range()
    below = ephemeral is not None and ephemeral[0] - count > LOWEST_BLOCK_PORT
    rng = random.Random()
    for _ in range(200):
        if below:
            assert ephemeral is not None
            base = rng.randrange(LOWEST_BLOCK_PORT, ephemeral[0] - count)
        else:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
                probe.bind((host, 0))
                base = int(probe.getsockname()[1])
        if base + count > 65535:
            continue
        socks: list[socket.socket] = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no {count} consecutive free UDP ports on {host}")


def launch_homes(scenario: str | Path | Scenario) -> list[tuple[float, float, float]]:
    """Geodetic (lat_deg, lon_deg, alt_m) of every UAV's launch point (ground, scenario z = 0)."""
    from uavctl.mavlink import ScenarioFrame
    from uavctl.scenario import Scenario, load_scenario

    s = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    frame = ScenarioFrame(s.origin.latitude_deg, s.origin.longitude_deg, s.origin.altitude_m)
    return [frame.xy_to_geodetic(float(x), float(y), 0.0) for x, y in s.launch_xy_m]


@dataclass(frozen=True)
class SimProcess:
    """One flight_sim process of a fleet: fleet vehicles `first` .. `first + count − 1`."""

    index: int
    first: int  # fleet index (0-based) of its first vehicle
    count: int
    base_port: int  # controller port of its first vehicle (fleet base + first)

    @property
    def first_system_id(self) -> int:
        return self.first + 1

    @property
    def vehicle_indices(self) -> range:
        return range(self.first, self.first + self.count)


@dataclass(frozen=True)
class FleetLayout:
    """`n_vehicles` vehicles over `len(processes)` flight_sim processes (see the module doc)."""

    n_vehicles: int
    base_port: int
    processes: tuple[SimProcess, ...]
    host: str = "127.0.0.1"

    def controller_port(self, vehicle: int) -> int:
        """The port vehicle `vehicle` (0-based) sends to and the controller listens on."""
        if not 0 <= vehicle < self.n_vehicles:
            raise IndexError(f"vehicle {vehicle} outside 0..{self.n_vehicles - 1}")
        return self.base_port + vehicle

    def vehicle_urls(self) -> list[str]:
        """`uavctl run --vehicle` URLs, in fleet order."""
        return [f"udpin:{self.host}:{self.controller_port(i)}" for i in range(self.n_vehicles)]

    def process_of(self, vehicle: int) -> SimProcess:
        for proc in self.processes:
            if vehicle in proc.vehicle_indices:
                return proc
        raise IndexError(f"vehicle {vehicle} outside 0..{self.n_vehicles - 1}")

    def describe(self) -> list[str]:
        """One line per process: its vehicles, system ids and controller ports."""
        return [
            f"flight_sim {p.index}: vehicles {p.first}..{p.first + p.count - 1}, system ids "
            f"{p.first_system_id}..{p.first_system_id + p.count - 1}, controller ports "
            f"{self.host}:{p.base_port}..{p.base_port + p.count - 1}"
            for p in self.processes
        ]


def default_process_count(n_vehicles: int) -> int:
    """Processes for `n_vehicles`: at most VEHICLES_PER_PROCESS each."""
    return max(1, math.ceil(n_vehicles / VEHICLES_PER_PROCESS))


def fleet_layout(
    n_vehicles: int, n_processes: int | None = None, base_port: int | None = None
) -> FleetLayout:
    """Split `n_vehicles` into `n_processes` contiguous blocks whose sizes differ by at most one
    (the first ones take the extra vehicle); `base_port`: the controller port of vehicle 0
    (default: a free block of `n_vehicles` ports on 127.0.0.1 now)."""
    if n_vehicles < 1:
        raise ValueError(f"a fleet needs at least one vehicle, got {n_vehicles}")
    if n_vehicles > MAX_SYSTEM_ID:
        raise ValueError(f"{n_vehicles} vehicles: MAVLink system ids go up to {MAX_SYSTEM_ID}")
    procs = default_process_count(n_vehicles) if n_processes is None else n_processes
    if not 1 <= procs <= n_vehicles:
        raise ValueError(f"{procs} processes for {n_vehicles} vehicles: need 1..{n_vehicles}")
    base = free_consecutive_udp_ports(n_vehicles) if base_port is None else base_port
    if not 1 <= base <= 65536 - n_vehicles:
        raise ValueError(f"base port {base}: ports {base}..{base + n_vehicles - 1} do not fit")
    size, extra = divmod(n_vehicles, procs)
    blocks = []
    first = 0
    for p in range(procs):
        count = size + (1 if p < extra else 0)
        blocks.append(SimProcess(index=p, first=first, count=count, base_port=base + first))
        first += count
    return FleetLayout(n_vehicles=n_vehicles, base_port=base, processes=tuple(blocks))


def flight_sim_command(
    homes: Sequence[tuple[float, float, float]],
    base_port: int,
    *,
    speed: float,
    flavour: str = "px4",
    airborne_alt_m: float | None = None,
    signing_key: Path | None = None,
    first_system_id: int = 1,
    bind_port: int = 0,
    gcs_port: int | None = None,
    gcs_port_per_vehicle: bool = False,
    failsafe_timeouts_s: tuple[float, float] | None = None,
    duration_s: float | None = SIM_DURATION_S,
    status_interval_s: float = 0.0,
    extra: Sequence[str] = (),
) -> list[str]:
    """The command line of one flight_sim process. `failsafe_timeouts_s` = (GCS-loss,
    offboard-loss) in sim seconds; None: the launcher's, scaled with the speed (see above).
    `duration_s` None: until SIGINT/SIGTERM."""
    cmd = [sys.executable, "-m", "flight_sim", "--vehicles", str(len(homes))]
    if first_system_id != 1:
        cmd += ["--first-system-id", str(first_system_id)]
    cmd += ["--speed", f"{speed:g}", "--flavour", flavour, "--base-port", str(base_port)]
    cmd += ["--bind-port", str(bind_port), "--status-interval", f"{status_interval_s:g}"]
    if duration_s is not None:
        cmd += ["--duration", f"{duration_s:g}"]
    if failsafe_timeouts_s is None:
        failsafe_timeouts_s = (
            max(MIN_GCS_TIMEOUT_S, GCS_TIMEOUT_PER_SPEED_S * speed),
            max(MIN_OFFBOARD_TIMEOUT_S, OFFBOARD_TIMEOUT_PER_SPEED_S * speed),
        )
    gcs_timeout_s, offboard_timeout_s = failsafe_timeouts_s
    cmd += ["--gcs-timeout-s", f"{gcs_timeout_s:g}"]
    cmd += ["--offboard-timeout-s", f"{offboard_timeout_s:g}"]
    # `--home=…`: a southern latitude's leading '-' would otherwise read as an option
    cmd += [f"--home={lat:.9f},{lon:.9f},{alt:.3f}" for lat, lon, alt in homes]
    if airborne_alt_m is not None:
        cmd += ["--airborne-alt", f"{airborne_alt_m:g}"]
    if signing_key is not None:
        cmd += ["--signing-key", str(signing_key)]
    if gcs_port is not None:
        cmd += ["--gcs-port", str(gcs_port)]
        if gcs_port_per_vehicle:
            cmd += ["--gcs-port-per-vehicle"]
    return [*cmd, *extra]


def fleet_commands(
    layout: FleetLayout,
    homes: Sequence[tuple[float, float, float]],
    *,
    speed: float,
    flavour: str = "px4",
    airborne_alt_m: float | None = None,
    signing_key: Path | None = None,
    bind_port: int = 0,
    gcs_port: int | None = None,
    gcs_port_per_vehicle: bool = False,
    failsafe_timeouts_s: tuple[float, float] | None = None,
    duration_s: float | None = SIM_DURATION_S,
    status_interval_s: float = 0.0,
    extra: Sequence[str] = (),
) -> list[list[str]]:
    """The flight_sim command line of every process of `layout` (homes in fleet order).

    Ports that are per vehicle follow the fleet index whatever the split: `bind_port` (vehicle i
    listens on BIND + i; 0 = ephemeral) and, with `gcs_port_per_vehicle`, `gcs_port` (GCS + i)."""
    if len(homes) != layout.n_vehicles:
        raise ValueError(f"{len(homes)} homes for a fleet of {layout.n_vehicles} vehicles")
    return [
        flight_sim_command(
            homes[p.first : p.first + p.count],
            p.base_port,
            speed=speed,
            flavour=flavour,
            airborne_alt_m=airborne_alt_m,
            signing_key=signing_key,
            first_system_id=p.first_system_id,
            bind_port=bind_port + p.first if bind_port else 0,
            gcs_port=(
                gcs_port + p.first if gcs_port is not None and gcs_port_per_vehicle else gcs_port
            ),
            gcs_port_per_vehicle=gcs_port_per_vehicle,
            failsafe_timeouts_s=failsafe_timeouts_s,
            duration_s=duration_s,
            status_interval_s=status_interval_s,
            extra=extra,
        )
        for p in layout.processes
    ]


def _wait_ready(proc: subprocess.Popen[str], stderr_path: Path, deadline: float) -> None:
    line = ""
    stdout = proc.stdout
    assert stdout is not None  # stdout=PIPE
    while time.monotonic() < deadline and proc.poll() is None:
        ready, _, _ = select.select([stdout], [], [], 0.5)
        if ready:
            line = stdout.readline().strip()
            break
    if line != "READY":
        # its stdout closed: give it a moment to exit, so that its status can be named
        with suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=2.0)
        raise RuntimeError(
            f"flight_sim did not print READY (exit {proc.poll()}); see {stderr_path}"
        )


@contextmanager
def _started(cmd: Sequence[str], stderr_path: Path) -> Iterator[subprocess.Popen[str]]:
    """Start flight_sim (no wait) and always stop it (SIGTERM, then kill)."""
    stderr_path.parent.mkdir(parents=True, exist_ok=True)
    with open(stderr_path, "w") as err:
        proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            yield proc
        finally:
            stop_process(proc)


@contextmanager
def running_flight_sim(cmd: Sequence[str], stderr_path: Path) -> Iterator[subprocess.Popen[str]]:
    """Start flight_sim, wait for READY, and always stop it (SIGTERM, then kill)."""
    with _started(cmd, stderr_path) as proc:
        _wait_ready(proc, stderr_path, time.monotonic() + READY_TIMEOUT_S)
        yield proc


@contextmanager
def running_fleet(
    commands: Sequence[Sequence[str]], stderr_dir: Path
) -> Iterator[list[subprocess.Popen[str]]]:
    """Start every process of a fleet at once (stderr to `stderr_dir`/flight_sim{p}.stderr.txt),
    wait until all print READY, and always stop them all."""
    with ExitStack() as stack:
        started = []
        for p, cmd in enumerate(commands):
            path = stderr_dir / f"flight_sim{p}.stderr.txt"
            started.append((stack.enter_context(_started(cmd, path)), path))
        deadline = time.monotonic() + READY_TIMEOUT_S
        for proc, path in started:
            _wait_ready(proc, path, deadline)
        yield [proc for proc, _ in started]


def stop_process(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=SIM_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=SIM_STOP_TIMEOUT_S)
