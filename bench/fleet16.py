"""A fleet of JSBSim vehicles in several flight_sim processes flown by `uavctl run`.

    python bench/fleet16.py [--scenario scenarios/large.toml] [--processes P] [--speed 1]
                            [--instants 12] [--planner kmeans] [--setpoints trajectory|step]
    python bench/fleet16.py --scenario scenarios/huge.toml --processes 4   # 64 vehicles

The vehicles (one per UAV of the scenario, at its launch points) are split over P processes by
`uavctl.simlaunch.fleet_layout` (default: 16 a process): vehicle i is system id i + 1 on
controller port BASE + i. Prints the run's summary: instants completed and on time (an instant
is on time when the controller read its end within 0.25 s of vehicle time of the schedule, i.e.
planning and streaming kept up), mean sum rate, setpoint rates (wall Hz, per vehicle) and the
end-of-instant tracking error (reported position vs commanded, m: the mean, the range of the
per-instant means over the vehicles, the max), the hops flown as trajectories, and the load
average.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from uavctl.scenario import Scenario, load_scenario
from uavctl.simlaunch import fleet_commands, fleet_layout, launch_homes, running_fleet

ON_TIME_S = 0.25  # vehicle seconds an instant's end may be read after its schedule


def initial_homes(scenario: Scenario) -> list[tuple[float, float, float]]:
    """Geodetic homes under the initial positions `uavctl run` computes for a planner without
    stored ones (`uavctl.planners.initial_uav_positions` at t = 0 of the scenario's own walk,
    the run's default)."""
    from uavctl.mavlink import ScenarioFrame
    from uavctl.planners import initial_uav_positions, planning_context

    t0 = time.monotonic()
    xy = initial_uav_positions(planning_context(scenario), scenario.ue_trajectory(1)[0])
    print(f"initial positions (launch points) computed in {time.monotonic() - t0:.1f} s")
    o = scenario.origin
    frame = ScenarioFrame(o.latitude_deg, o.longitude_deg, o.altitude_m)
    return [frame.xy_to_geodetic(float(x), float(y), 0.0) for x, y in xy]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/large.toml")
    parser.add_argument("--processes", type=int, default=None, help="default: 16 vehicles each")
    parser.add_argument("--speed", type=float, default=1.0, help="sim speed factor (default 1)")
    parser.add_argument("--instants", type=int, default=12)
    parser.add_argument("--planner", default="kmeans")
    parser.add_argument(
        "--setpoints", default=None, help="uavctl run --setpoints (default: the run's default)"
    )
    parser.add_argument(
        "--transit-timeout-s",
        type=float,
        default=None,
        help="wall s for the flight to the initial positions (default: 300 s at --speed 4 and "
        "up, scaled as 1200 / speed below: at 1x a 6 km transit takes 10 min)",
    )
    parser.add_argument(
        "--launch-at-initial",
        action="store_true",
        help="launch every vehicle under its initial position (the controller's own choice at "
        "t = 0, the grid optimum or the local search), so that the run flies take-off and the "
        "instant loop, not a transit of up to 18 km from the scenario's launch block (huge.toml)",
    )
    parser.add_argument("--out", default="runs/bench/fleet")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    homes = launch_homes(scenario)
    if args.launch_at_initial:
        homes = initial_homes(scenario)
    layout = fleet_layout(len(homes), args.processes)
    out = Path(args.out)
    if (out / "run").exists():
        sys.exit(f"{out / 'run'} exists: choose another --out (results are never overwritten)")
    out.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()[0]
    for line in layout.describe():
        print(line)
    cmds = fleet_commands(layout, homes, speed=args.speed)
    with running_fleet(cmds, out) as procs:
        run = [
            sys.executable, "-m", "uavctl", "run", "--scenario", args.scenario,
            "--planner", args.planner, "--instants", str(args.instants),
            "--out", str(out / "run"), "--no-live",
        ]  # fmt: skip
        for url in layout.vehicle_urls():
            run += ["--vehicle", url]
        if args.setpoints is not None:
            run += ["--setpoints", args.setpoints]
        transit_s = args.transit_timeout_s or max(300.0, 1200.0 / args.speed)
        run += ["--transit-timeout-s", f"{transit_s:g}"]
        start = time.monotonic()
        rc = subprocess.run(run, check=False).returncode
        wall_s = time.monotonic() - start
        sims_alive = all(p.poll() is None for p in procs)
    summary = json.loads((out / "run" / "summary.json").read_text())
    with open(out / "run" / "instants.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    late_s = [
        float(r["vehicle_time_end_s"]) - float(r["vehicle_time_start_s"]) - scenario.instant_s
        for r in rows
    ]
    errors = [r["mean"] for r in summary["position_error_m"] if r["mean"] is not None]
    per_instant = [
        statistics.mean(
            float(r[f"uav{j}_error_m"])
            for j in range(layout.n_vehicles)
            if r[f"uav{j}_link"] == "ok" and r[f"uav{j}_error_m"] != ""
        )
        for r in rows
    ]
    rates = [r["min"] for r in summary["setpoint_rate_hz"] if r["min"] is not None]
    print(
        json.dumps(
            {
                "rc": rc,
                "scenario": scenario.name,
                "vehicles": layout.n_vehicles,
                "processes": len(layout.processes),
                "sims_alive_at_end": sims_alive,
                "speed": args.speed,
                "planner": args.planner,
                "wall_s": round(wall_s, 1),
                "instants_completed": summary["instants_completed"],
                "instants_on_time": sum(s <= ON_TIME_S for s in late_s),
                "instant_end_late_s_max": round(max(late_s), 3) if late_s else None,
                "mean_sum_rate_bps": summary["mean_sum_rate_bps"],
                "setpoint_rate_min_hz": min(rates) if rates else None,
                "setpoints": summary.get("setpoints"),
                "trajectory_hops": summary.get("trajectory_hops"),
                "position_error_mean_m": statistics.mean(errors) if errors else None,
                "position_error_per_instant_m": (
                    [round(min(per_instant), 2), round(max(per_instant), 2)]
                    if per_instant
                    else None
                ),
                "position_error_max_m": max(
                    (r["max"] for r in summary["position_error_m"] if r["max"] is not None),
                    default=None,
                ),
                "load_average_start_end": [round(load0, 2), round(os.getloadavg()[0], 2)],
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
