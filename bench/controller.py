"""Controller benchmark: compute per instant (planner + network model + rewards) and the setpoint
rate the streamer achieves to N real flight_sim vehicles.

    python bench/controller.py                      # kmeans, 4 and 16 vehicles
    python bench/controller.py --planner dqn:policies/paper-dqn --sizes 4
    python bench/controller.py --scenario scenarios/large.toml --sizes 16 --no-sim

Targets (issue 5): ≥ 10 Hz setpoints to each of 16 vehicles; ≤ 5 ms planner + netmodel compute
per instant with the DQN bundle. The compute part uses the paper scenario (500 UEs) or
`--scenario`; for N ≠ its UAV count the planning context is widened to N UAVs (DQN bundles are
trained for one fleet size).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np

INSTANTS = 50  # --instants
RATE_MEASURE_S = 5.0
SIM_SPEED = 1.0


def compute_ms(
    planner_spec: str,
    n_uavs: int,
    scenario_path: str = "scenarios/paper.toml",
    instants: int = INSTANTS,
) -> tuple[float, float, str]:
    """(median, p95) ms of plan + evaluate + sequential_rewards per instant, planner used.

    A DQN bundle made for another fleet size cannot act for this one: k-means stands in then.
    """
    from uavctl.netmodel import evaluate, fading_gains
    from uavctl.netmodel.reward import sequential_rewards
    from uavctl.planners import make_planner, planning_context
    from uavctl.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    context = dataclasses.replace(planning_context(scenario), n_uavs=n_uavs)
    from uavctl.policy import BundleError

    try:
        planner = make_planner(
            planner_spec, context, scenario if n_uavs == scenario.n_uavs else None
        )
    except BundleError:
        planner_spec = "kmeans"
        planner = make_planner(planner_spec, context, None)
    ue = scenario.ue_trajectory(instants)
    rng = np.random.default_rng(0)
    uav = rng.uniform(0, scenario.width_m, (n_uavs, 2))
    planner.reset(uav)
    network = context.network
    n_bs = n_uavs + network.n_gbs
    times = []
    plan_times = []
    for t in range(instants):
        start = time.perf_counter()
        new = np.asarray(planner.plan(ue[t], uav, t))
        plan_times.append((time.perf_counter() - start) * 1e3)
        reported = np.column_stack([new, np.full(n_uavs, scenario.uav_altitude_m)])
        h = fading_gains(scenario.seeds.fading, t, ue.shape[1], n_bs, scenario.fading)
        evaluate(network, ue[t], reported, h)
        before = np.column_stack([uav, np.full(n_uavs, scenario.uav_altitude_m)])
        sequential_rewards(network, ue[t], before, reported, h)
        times.append((time.perf_counter() - start) * 1e3)
        uav = new
    times = times[1:]  # first call warms caches / JIT
    PLAN_MS_MEDIAN[0] = statistics.median(plan_times[1:] or plan_times)
    return statistics.median(times), float(np.percentile(times, 95)), planner_spec


# median ms of the planner's part of the last compute_ms() (the rest: evaluate + rewards)
PLAN_MS_MEDIAN = [float("nan")]


def setpoint_rates_hz(n_vehicles: int) -> tuple[list[float], int]:
    """Stream setpoints (vehicles stay disarmed) to N flight_sim vehicles, in as many processes
    as `uavctl.simlaunch.fleet_layout` gives (16 each); (achieved Hz each, processes)."""
    from pathlib import Path
    from tempfile import TemporaryDirectory

    from uavctl.mavlink import FleetLink, PositionTarget, SetpointStreamer
    from uavctl.simlaunch import fleet_commands, fleet_layout, running_fleet

    layout = fleet_layout(n_vehicles)
    homes = [(48.4634 + 1e-4 * k, -123.3117, 30.0) for k in range(n_vehicles)]
    cmds = fleet_commands(layout, homes, speed=SIM_SPEED)
    with TemporaryDirectory() as tmp, running_fleet(cmds, Path(tmp)):
        urls = layout.vehicle_urls()
        with FleetLink(urls) as fleet, SetpointStreamer(rate_hz=20.0) as streamer:
            fleet.wait_heartbeats(30)
            for link in fleet:
                streamer.set_target(link, PositionTarget(0.0, 0.0, 0.0))
            time.sleep(RATE_MEASURE_S)
            return [streamer.achieved_rate_hz(link) for link in fleet], len(layout.processes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--planner", default="kmeans")
    parser.add_argument("--sizes", type=int, nargs="+", default=[4, 16])
    parser.add_argument("--scenario", default="scenarios/paper.toml", help="UEs and area")
    parser.add_argument("--instants", type=int, default=INSTANTS, help="timed instants")
    parser.add_argument("--no-sim", action="store_true", help="compute only")
    args = parser.parse_args()
    for n in args.sizes:
        med, p95, used = compute_ms(args.planner, n, args.scenario, args.instants)
        line = f"{n:3d} UAVs  {used:<22} compute/instant median {med:7.2f} ms"
        line += f" p95 {p95:7.2f} ms (planner {PLAN_MS_MEDIAN[0]:.2f} ms)"
        if not args.no_sim:
            rates, procs = setpoint_rates_hz(n)
            line += f"  setpoints min {min(rates):5.1f} Hz mean {statistics.mean(rates):5.1f} Hz"
            line += f" ({procs} flight_sim process{'es' if procs > 1 else ''})"
        print(line, flush=True)


if __name__ == "__main__":
    main()
