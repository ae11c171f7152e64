"""Benchmark: sim seconds per wall second for 1, 4 and 16 vehicles, with the autopilot flying
(airborne, holding, then tracking a moving target) and MAVLink telemetry going out over loopback
UDP at the default rates. Prints the three side by side.

    python bench/flight_sim.py [--sim-seconds 20] [--compare REV] [--repeat 2]

``--compare REV`` also measures flight_sim as committed at git revision REV (exported to a
temporary folder), alternating old and new runs in child processes so that both see the same
machine load, and prints the ratio new/old per vehicle count.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time

# This file is named like the package: drop its own folder from the path before importing it.
_HERE = os.path.dirname(os.path.abspath(__file__))
_REPO = os.path.dirname(_HERE)
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _HERE]

VEHICLE_COUNTS = (1, 4, 16)
TARGETS = {1: None, 4: 100.0, 16: 10.0}


def measure(vehicles: int, sim_seconds: float) -> float:
    from flight_sim.autopilot import Target
    from flight_sim.runner import Runner, SimConfig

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


def _child(tree: str, vehicles: int, sim_seconds: float) -> float:
    """One measurement in a fresh interpreter with ``tree``'s flight_sim first on the path."""
    env = dict(os.environ, PYTHONPATH=tree)
    out = subprocess.run(
        [
            sys.executable,
            os.path.abspath(__file__),
            *("--worker", str(vehicles), "--sim-seconds", str(sim_seconds)),
        ],
        env=env,
        cwd=tree,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return float(out.strip().splitlines()[-1])


def _export(rev: str, into: str) -> None:
    archive = os.path.join(into, "old.tar")
    subprocess.run(["git", "-C", _REPO, "archive", "-o", archive, rev, "flight_sim"], check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into, filter="data")


def _row(n: int, rate: float) -> str:
    target = TARGETS[n]
    mark = "" if target is None else ("  ok" if rate >= target else "  BELOW")
    return f"{n:>8} {rate:>14.1f}x {('' if target is None else f'{target:.0f}x'):>8}{mark}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-seconds", type=float, default=20.0)
    parser.add_argument("--compare", metavar="REV", help="also measure flight_sim at git REV")
    parser.add_argument("--repeat", type=int, default=2, help="runs per side with --compare")
    parser.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker is not None:
        print(measure(args.worker, args.sim_seconds))
        return
    if args.compare is None:
        results = {n: measure(n, args.sim_seconds) for n in VEHICLE_COUNTS}
        print(f"{'vehicles':>8} {'sim s / wall s':>15} {'target':>8}")
        for n, rate in results.items():
            print(_row(n, rate))
        return
    with tempfile.TemporaryDirectory() as old_tree:
        _export(args.compare, old_tree)
        old: dict[int, list[float]] = {n: [] for n in VEHICLE_COUNTS}
        new: dict[int, list[float]] = {n: [] for n in VEHICLE_COUNTS}
        for _ in range(args.repeat):
            for n in VEHICLE_COUNTS:
                # Interleaved, so a load change on the machine hits both sides alike.
                old[n].append(_child(old_tree, n, args.sim_seconds))
                new[n].append(_child(_REPO, n, args.sim_seconds))
    print(f"old = {args.compare}, new = working tree; median of {args.repeat} runs each")
    print(f"{'vehicles':>8} {'old':>9} {'new':>9} {'new/old':>8} {'target':>8}")
    for n in VEHICLE_COUNTS:
        o, w = statistics.median(old[n]), statistics.median(new[n])
        target = TARGETS[n]
        mark = "" if target is None else ("  ok" if w >= target else "  BELOW")
        tgt = "" if target is None else f"{target:.0f}x"
        print(f"{n:>8} {o:>8.1f}x {w:>8.1f}x {w / o:>7.2f}x {tgt:>8}{mark}")


if __name__ == "__main__":
    main()
