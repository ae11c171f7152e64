"""Benchmark: sim seconds per wall second for 1, 4 and 16 vehicles, with the autopilot flying
(airborne, holding, then tracking a moving target) and MAVLink telemetry going out over loopback
UDP at the default rates. Prints the three side by side.

    python bench/flight_sim.py [--sim-seconds 20] [--compare REV] [--repeat 2]
                               [--fleet 64 --processes 4]

Two references beside them: "physics only", JSBSim alone stepping 16 of the F450s that
flight_sim's ``Vehicle`` loads (hover throttle, no autopilot, no MAVLink, in the runner's window
order): the ceiling of one process on this machine; and, with ``--fleet N``, N vehicles in
``--processes P`` real ``python -m flight_sim --speed 0`` processes laid out by
``uavctl.simlaunch.fleet_layout`` (telemetry to the controller ports, hovering), whose rate is
that of its slowest process (they run at once on the machine's cores).

``--compare REV`` also measures flight_sim as committed at git revision REV (exported to a
temporary folder), alternating old and new runs in child processes so that both see the same
machine load, and prints the ratio new/old per vehicle count, and for "physics only" (the model
flight_sim loads can differ between the two).
"""

from __future__ import annotations

import argparse
import math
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
TARGETS = {1: None, 4: 100.0, 16: 40.0}
PHYSICS_VEHICLES = 16
PHYSICS_WINDOW_TICKS = 2  # flight_sim.runner.POLL_EVERY_TICKS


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
        start_cpu = time.process_time()
        runner.run_for(sim_seconds)
        wall_s = time.perf_counter() - start
        _LAST_CPU_S[0] = time.process_time() - start_cpu
    sink.close()
    return sim_seconds / wall_s


# CPU seconds of the last measure() / measure_physics(): on an oversubscribed machine sim s per
# CPU s compares code, sim s per wall s also counts the waits for a core.
_LAST_CPU_S = [math.nan]


def measure_physics(vehicles: int, sim_seconds: float) -> float:
    """JSBSim alone: ``vehicles`` F450s airborne at hover throttle, ``fdm.run()`` only."""
    from flight_sim.vehicle import CONTROL_DT_S, Geodetic, Vehicle

    fleet = [
        Vehicle(Geodetic(47.397742, 8.545594 + 1e-4 * i, 488.0), airborne_alt_m=30.0, seed=i + 1)
        for i in range(vehicles)
    ]
    runs = []
    for v in fleet:
        v.fdm.set_dt(CONTROL_DT_S)
        v.fdm["fcs/throttle-cmd-norm"] = 0.414
        runs.append(v.fdm.run)
    windows = round(sim_seconds / CONTROL_DT_S) // PHYSICS_WINDOW_TICKS
    start = time.perf_counter()
    start_cpu = time.process_time()
    for _ in range(windows):
        for run in runs:
            for _ in range(PHYSICS_WINDOW_TICKS):
                run()
    _LAST_CPU_S[0] = time.process_time() - start_cpu
    return windows * PHYSICS_WINDOW_TICKS * CONTROL_DT_S / (time.perf_counter() - start)


def measure_fleet(
    tree: str, vehicles: int, processes: int, sim_seconds: float, system_ids: bool = True
) -> tuple[float, list[float]]:
    """(fleet rate, per-process rates) of ``vehicles`` in ``processes`` flight_sim processes
    of ``tree``, unpaced, from each one's READY to its exit after ``sim_seconds``."""
    import select

    sys.path.insert(0, _REPO)
    from uavctl.simlaunch import fleet_commands, fleet_layout, stop_process

    layout = fleet_layout(vehicles, processes)
    sinks = []
    for i in range(vehicles):
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.bind(("127.0.0.1", layout.controller_port(i)))
        sinks.append(sink)
    homes = [
        (47.397742 + 1e-4 * (i // 8), 8.545594 + 1.5e-4 * (i % 8), 488.0) for i in range(vehicles)
    ]
    cmds = fleet_commands(
        layout, homes, speed=0.0, airborne_alt_m=30.0, extra=["--duration", f"{sim_seconds:g}"]
    )
    if not system_ids:  # a flight_sim from before --first-system-id: ids repeat per process
        for cmd in cmds:
            if "--first-system-id" in cmd:
                k = cmd.index("--first-system-id")
                del cmd[k : k + 2]
    env = dict(os.environ, PYTHONPATH=tree)
    procs = [
        subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                         env=env, cwd=tree)
        for cmd in cmds
    ]  # fmt: skip
    try:
        ready_at: dict[int, float] = {}
        while len(ready_at) < len(procs):
            waiting = [p.stdout for k, p in enumerate(procs) if k not in ready_at]
            readable, _, _ = select.select(waiting, [], [], 60.0)
            if not readable:
                raise RuntimeError("flight_sim did not print READY within 60 s")
            for k, p in enumerate(procs):
                if p.stdout in readable and k not in ready_at:
                    if p.stdout.readline().strip() != "READY":
                        raise RuntimeError(f"flight_sim {k} exited before READY")
                    ready_at[k] = time.perf_counter()
        done_at: dict[int, float] = {}
        while len(done_at) < len(procs):
            for k, p in enumerate(procs):
                if k not in done_at and p.poll() is not None:
                    done_at[k] = time.perf_counter()
            time.sleep(0.005)
    finally:
        for p in procs:
            stop_process(p)
        for sink in sinks:
            sink.close()
    rates = [sim_seconds / (done_at[k] - ready_at[k]) for k in range(len(procs))]
    return min(rates), rates


def _child(
    tree: str, vehicles: int, sim_seconds: float, physics: bool = False
) -> tuple[float, float]:
    """(sim s / wall s, sim s / CPU s) measured in a fresh interpreter with ``tree``'s
    flight_sim first on the path."""
    env = dict(os.environ, PYTHONPATH=tree)
    out = subprocess.run(
        [
            sys.executable,
            os.path.abspath(__file__),
            *("--worker", str(vehicles), "--sim-seconds", str(sim_seconds)),
            *(["--physics-only"] if physics else []),
        ],
        env=env,
        cwd=tree,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    wall, cpu = out.strip().splitlines()[-1].split()
    return float(wall), float(cpu)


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
    parser.add_argument("--fleet", type=int, default=0, help="vehicles across processes")
    parser.add_argument("--processes", type=int, default=4, help="processes for --fleet")
    parser.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--physics-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    if args.worker is not None:
        rate = (measure_physics if args.physics_only else measure)(args.worker, args.sim_seconds)
        print(rate, args.sim_seconds / _LAST_CPU_S[0])
        return
    if args.compare is None:
        results = {n: measure(n, args.sim_seconds) for n in VEHICLE_COUNTS}
        physics = measure_physics(PHYSICS_VEHICLES, args.sim_seconds)
        print(f"{'vehicles':>8} {'sim s / wall s':>15} {'target':>8}")
        for n, rate in results.items():
            print(_row(n, rate))
        print(f"{PHYSICS_VEHICLES:>8} {physics:>14.1f}x           JSBSim physics only (ceiling)")
        if args.fleet:
            fleet, rates = measure_fleet(_REPO, args.fleet, args.processes, args.sim_seconds)
            print(
                f"{args.fleet:>8} {fleet:>14.1f}x           in {args.processes} processes "
                f"(slowest; each {', '.join(f'{r:.1f}x' for r in rates)})"
            )
        print(f"load average at end: {os.getloadavg()[0]:.2f}")
        return
    with tempfile.TemporaryDirectory() as old_tree:
        _export(args.compare, old_tree)
        old: dict[int, list[tuple[float, float]]] = {n: [] for n in VEHICLE_COUNTS}
        new: dict[int, list[tuple[float, float]]] = {n: [] for n in VEHICLE_COUNTS}
        physics: list[tuple[float, float]] = []
        old_physics: list[tuple[float, float]] = []
        old_fleet: list[float] = []
        new_fleet: list[float] = []
        for r in range(args.repeat):
            # Interleaved, so a load change on the machine hits both sides alike; the side that
            # runs first swaps every repeat (with old always first, "physics only", the same
            # code on both sides, read 1.03-1.11x new/old in three runs).
            sides = [(old_tree, old, old_physics), (_REPO, new, physics)]
            if r % 2:
                sides.reverse()
            for n in VEHICLE_COUNTS:
                for tree, results, _ in sides:
                    results[n].append(_child(tree, n, args.sim_seconds))
            # Both sides: the physics itself can change (flight_sim's own lean F450 model).
            for tree, _, physics_results in sides:
                physics_results.append(
                    _child(tree, PHYSICS_VEHICLES, args.sim_seconds, physics=True)
                )
            if args.fleet:
                o = measure_fleet(old_tree, args.fleet, args.processes, args.sim_seconds, False)
                w = measure_fleet(_REPO, args.fleet, args.processes, args.sim_seconds)
                old_fleet.append(o[0])
                new_fleet.append(w[0])
    print(f"old = {args.compare}, new = working tree; median of {args.repeat} runs each")
    print("sim s per wall s (per CPU s of the process in brackets: what the code costs)")
    print(
        f"{'vehicles':>8} {'old':>9} {'new':>9} {'new/old':>8} {'target':>8}   "
        f"{'[old':>8} {'new':>8} {'new/old]':>9}"
    )
    for n in VEHICLE_COUNTS:
        o = statistics.median(r[0] for r in old[n])
        w = statistics.median(r[0] for r in new[n])
        oc = statistics.median(r[1] for r in old[n])
        wc = statistics.median(r[1] for r in new[n])
        target = TARGETS[n]
        mark = "" if target is None else ("ok" if w >= target else "BELOW")
        tgt = "" if target is None else f"{target:.0f}x"
        print(
            f"{n:>8} {o:>8.1f}x {w:>8.1f}x {w / o:>7.2f}x {tgt:>8} {mark:<5} "
            f"[{oc:>7.1f}x {wc:>7.1f}x {wc / oc:>7.2f}x]"
        )
    o = statistics.median(r[0] for r in old_physics)
    p = statistics.median(r[0] for r in physics)
    oc = statistics.median(r[1] for r in old_physics)
    pc = statistics.median(r[1] for r in physics)
    print(
        f"{PHYSICS_VEHICLES:>8} {o:>8.1f}x {p:>8.1f}x {p / o:>7.2f}x  JSBSim physics only "
        f"(ceiling) [{oc:>7.1f}x {pc:>7.1f}x {pc / oc:>7.2f}x]"
    )
    if args.fleet:
        o, w = statistics.median(old_fleet), statistics.median(new_fleet)
        print(
            f"{args.fleet:>8} {o:>8.1f}x {w:>8.1f}x {w / o:>7.2f}x  in {args.processes} "
            "processes (the slowest one)"
        )
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
