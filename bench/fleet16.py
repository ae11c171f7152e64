"""16 JSBSim vehicles in two flight_sim processes (8 each) flown by `uavctl run` (large fleet).

    .venv/bin/python bench/fleet16.py [--speed 4] [--instants 4] [--planner kmeans]

Prints the run's summary: instants completed, mean sum rate, setpoint rate and position error.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from contextlib import ExitStack
from pathlib import Path

from uavctl.simlaunch import (
    flight_sim_command,
    free_consecutive_udp_ports,
    launch_homes,
    running_flight_sim,
)

SCENARIO = "scenarios/large.toml"
VEHICLES_PER_PROCESS = 8  # one flight_sim process per core keeps 16 vehicles above real time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=4.0, help="sim speed factor")
    parser.add_argument("--instants", type=int, default=4)
    parser.add_argument("--planner", default="kmeans")
    parser.add_argument("--out", default="runs/bench/fleet16")
    args = parser.parse_args()
    homes = launch_homes(SCENARIO)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = free_consecutive_udp_ports(len(homes))
    with ExitStack() as stack:
        for k in range(0, len(homes), VEHICLES_PER_PROCESS):
            cmd = flight_sim_command(
                homes[k : k + VEHICLES_PER_PROCESS], base + k, speed=args.speed
            )
            stack.enter_context(running_flight_sim(cmd, out / f"flight_sim{k}.stderr.txt"))
        run = [
            sys.executable,
            "-m",
            "uavctl",
            "run",
            "--scenario",
            SCENARIO,
            "--planner",
            args.planner,
            "--instants",
            str(args.instants),
            "--out",
            str(out / "run"),
            "--no-live",
        ]
        for i in range(len(homes)):
            run += ["--vehicle", f"udpin:127.0.0.1:{base + i}"]
        start = time.monotonic()
        rc = subprocess.run(run, check=False).returncode
        wall_s = time.monotonic() - start
    summary = json.loads((out / "run" / "summary.json").read_text())
    print(
        json.dumps(
            {
                "rc": rc,
                "wall_s": round(wall_s, 1),
                "speed": args.speed,
                "instants_completed": summary["instants_completed"],
                "mean_sum_rate_bps": summary["mean_sum_rate_bps"],
                "setpoint_rate_min_hz": min(r["min"] for r in summary["setpoint_rate_hz"]),
                "position_error_mean_m": statistics.mean(
                    r["mean"] for r in summary["position_error_m"]
                ),
                "position_error_max_m": max(r["max"] for r in summary["position_error_m"]),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
