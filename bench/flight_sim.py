"""Benchmark: sim seconds per wall second for 1, 4 and 16 vehicles, with the autopilot flying
(airborne, holding, then tracking a moving target) and MAVLink telemetry going out over loopback
UDP at the default rates. Prints the three side by side.

    python bench/flight_sim.py [--sim-seconds 20]
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time

# This file is named like the package: drop its own folder from the path before importing it.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _HERE]

from flight_sim.autopilot import Target  # noqa: E402
from flight_sim.runner import Runner, SimConfig  # noqa: E402


def measure(vehicles: int, sim_seconds: float) -> float:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 16)
    config = SimConfig(
        vehicles=vehicles,
        speed=0.0,
        airborne_alt_m=30.0,
        bind_port=0,
        gcs_port=sink.getsockname()[1],
        base_port=0,
    )
    with Runner(config) as runner:
        for i, v in enumerate(runner.vehicles):
            v.autopilot.track(Target(north_m=40.0 + i, east_m=20.0, down_m=-30.0, yaw_rad=0.0))
        start = time.perf_counter()
        runner.run_for(sim_seconds)
        wall_s = time.perf_counter() - start
    sink.close()
    return sim_seconds / wall_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-seconds", type=float, default=20.0)
    args = parser.parse_args()
    results = {n: measure(n, args.sim_seconds) for n in (1, 4, 16)}
    targets = {1: None, 4: 100.0, 16: 10.0}
    print(f"{'vehicles':>8} {'sim s / wall s':>15} {'target':>8}")
    for n, rate in results.items():
        target = targets[n]
        mark = "" if target is None else ("  ok" if rate >= target else "  BELOW")
        print(f"{n:>8} {rate:>14.1f}x {('' if target is None else f'{target:.0f}x'):>8}{mark}")


if __name__ == "__main__":
    main()
