"""Launching `python -m flight_sim` for the demo, the tests and the benchmarks.

Free UDP ports, the simulator's command line (homes from a scenario's launch points, failsafe
timeouts scaled with the speed factor) and the process (wait for READY, always stop it). The
simulator is a separate process that never imports uavctl; they meet over MAVLink on UDP.
"""

from __future__ import annotations

import select
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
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


def free_consecutive_udp_ports(count: int, host: str = "127.0.0.1") -> int:
    """A base port such that base..base+count−1 are free on `host` right now."""
    for _ in range(100):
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


def flight_sim_command(
    homes: Sequence[tuple[float, float, float]],
    base_port: int,
    *,
    speed: float,
    flavour: str = "px4",
    airborne_alt_m: float | None = None,
    signing_key: Path | None = None,
    extra: Sequence[str] = (),
) -> list[str]:
    cmd = [sys.executable, "-m", "flight_sim", "--vehicles", str(len(homes))]
    cmd += ["--speed", f"{speed:g}", "--flavour", flavour, "--base-port", str(base_port)]
    cmd += ["--bind-port", "0", "--status-interval", "0", "--duration", f"{SIM_DURATION_S:g}"]
    cmd += ["--gcs-timeout-s", f"{max(MIN_GCS_TIMEOUT_S, GCS_TIMEOUT_PER_SPEED_S * speed):g}"]
    cmd += [
        "--offboard-timeout-s",
        f"{max(MIN_OFFBOARD_TIMEOUT_S, OFFBOARD_TIMEOUT_PER_SPEED_S * speed):g}",
    ]
    for lat, lon, alt in homes:
        cmd += ["--home", f"{lat:.9f},{lon:.9f},{alt:.3f}"]
    if airborne_alt_m is not None:
        cmd += ["--airborne-alt", f"{airborne_alt_m:g}"]
    if signing_key is not None:
        cmd += ["--signing-key", str(signing_key)]
    return [*cmd, *extra]


@contextmanager
def running_flight_sim(cmd: Sequence[str], stderr_path: Path) -> Iterator[subprocess.Popen[str]]:
    """Start flight_sim, wait for READY, and always stop it (SIGTERM, then kill)."""
    stderr_path.parent.mkdir(parents=True, exist_ok=True)
    with open(stderr_path, "w") as err:
        proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            deadline = time.monotonic() + READY_TIMEOUT_S
            line = ""
            stdout = proc.stdout
            assert stdout is not None  # stdout=PIPE
            while time.monotonic() < deadline and proc.poll() is None:
                ready, _, _ = select.select([stdout], [], [], 0.5)
                if ready:
                    line = stdout.readline().strip()
                    break
            if line != "READY":
                raise RuntimeError(
                    f"flight_sim did not print READY (exit {proc.poll()}); see {stderr_path}"
                )
            yield proc
        finally:
            stop_process(proc)


def stop_process(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=SIM_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=SIM_STOP_TIMEOUT_S)
