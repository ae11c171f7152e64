"""`uavctl demo`: the main job on embedded defaults.

Starts `python -m flight_sim` with the paper scenario's vehicles at their launch points (homes from
the scenario origin + launch_xy_m, exact WGS-84), runs the controller with the shipped
`dqn-gain-lead-route` (kmeans when no bundle is shipped, saying so) for a short horizon, stops the
simulator and prints where the run directory and its plots are.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from uavctl.commands._common import (
    InputError,
    add_out,
    add_scenario,
    check_instants,
    check_planners,
    check_positive,
    load_scenario_checked,
    make_output,
    refuse,
)
from uavctl.simlaunch import (
    flight_sim_command,
    free_consecutive_udp_ports,
    launch_homes,
    running_flight_sim,
)

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

DEFAULT_SCENARIO = "paper"  # shipped, found wherever uavctl is installed (uavctl.resources)
# the best shipped policy on the paper walks and on held-out crowd motions (docs/dqn.md)
DEFAULT_POLICY = "dqn-gain-lead-route"
# for a fleet or area the default was not trained for: the fleet-agnostic policy
FLEET_POLICY = "dqn-fleet-distil-guard"
DEFAULT_INSTANTS = 30
DEFAULT_SPEED = 20.0  # sim s per wall s: 4 vehicles run ≈ 65× on a loaded 2-core machine


def configure(parser: argparse.ArgumentParser) -> None:
    from uavctl.planners.registry import add_planner_list, planner_choices

    add_planner_list(parser)
    add_scenario(parser, DEFAULT_SCENARIO)
    parser.add_argument(
        "--planner",
        default=None,
        metavar="SPEC",
        help=f"the planner flown: {planner_choices()} (listed below; default: "
        f"dqn:{DEFAULT_POLICY} where it fits the scenario, else dqn:{FLEET_POLICY} within its "
        "trained ranges, else kmeans)",
    )
    parser.add_argument(
        "--instants",
        type=int,
        default=DEFAULT_INSTANTS,
        metavar="N",
        help="horizon in instants, 1 … the scenario's T",
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=DEFAULT_SPEED,
        metavar="X",
        help="simulation speed, sim seconds per wall-clock second",
    )
    add_out(parser, "demo", "run directory")
    parser.add_argument("--no-live", action="store_true", help="no live progress view")


def main(args: argparse.Namespace) -> int:
    from uavctl.commands.run import abort_line
    from uavctl.controller import RunConfig, run_controller
    from uavctl.plotting import plot_run
    from uavctl.plotting.animation import AnimationError, animate_run
    from uavctl.recording import load_run
    from uavctl.replay import ReplayError

    planner = args.planner
    try:
        scenario = load_scenario_checked(args.scenario)
        check_instants(args.instants, scenario)
        check_positive(args.speed, "--speed")
        if planner is None:
            planner = default_planner(scenario)  # built and checked there
        else:
            check_planners([planner], scenario)
        out = make_output(args.out, "demo")
    except InputError as exc:
        return refuse("demo", exc)
    homes = launch_homes(scenario)
    base = free_consecutive_udp_ports(len(homes))
    cmd = flight_sim_command(homes, base, speed=args.speed)
    print(
        f"uavctl demo: {len(homes)} JSBSim vehicles at {args.speed:g}× on 127.0.0.1:{base}+, "
        f"planner {planner}, {args.instants} instants → {out}"
    )
    started = time.monotonic()
    try:
        with running_flight_sim(cmd, out / "flight_sim.stderr.txt"):
            config = RunConfig(
                scenario_path=scenario.path if scenario.path is not None else Path(args.scenario),
                planner_spec=planner,
                vehicles=[f"udpin:127.0.0.1:{base + k}" for k in range(len(homes))],
                out_dir=out,
                instants=args.instants,
                live=not args.no_live,
                extra_metadata={"demo": {"sim_speed": args.speed, "flight_sim_cmd": cmd}},
            )
            result = run_controller(config)
    except Exception as exc:  # one line, never a traceback; the run dir says it is incomplete
        print(f"uavctl demo: {abort_line(exc)}\nrun directory (incomplete): {out}", file=sys.stderr)
        return 1
    plots = plot_run(load_run(out))
    try:
        video = animate_run(out)
        plots.append(video.path)
        print(
            f"uavctl demo: animation of {video.frames} instants drawn in {video.render_s:.1f} s "
            f"+ {video.encode_s:.1f} s set-up and encoding ({video.writer.split()[0]})"
        )
    except (AnimationError, ReplayError, OSError) as exc:  # the flight itself is kept
        print(f"uavctl demo: no animation: {exc}", file=sys.stderr)
    s = result.summary
    mean = s["mean_sum_rate_bps"]
    print(
        f"uavctl demo: {s['instants_completed']}/{s['instants_requested']} instants in "
        f"{time.monotonic() - started:.0f} s wall, mean sum rate "
        f"{'n/a' if mean is None else f'{mean / 1e9:.3f} Gbit/s'} (reported positions)"
    )
    print(f"run directory: {out}{os.sep}")
    for p in plots:
        print(f"plot: {p}")
    return 0 if s["completed"] else 1


def default_planner(scenario: Scenario) -> str:
    """`dqn:DEFAULT_POLICY` where it can fly `scenario` (its fleet size, area and step), else
    the fleet-agnostic `dqn:FLEET_POLICY` inside its trained ranges, else `kmeans`; says why
    when it is not the first."""
    from uavctl.resources import shipped_policy

    why = []
    for name in (DEFAULT_POLICY, FLEET_POLICY):
        if shipped_policy(name) is None:
            why.append(f"no shipped policy {name}")
            continue
        try:
            check_planners([f"dqn:{name}"], scenario)
        except InputError as exc:
            why.append(str(exc))
            continue
        if why:
            print(f"uavctl demo: {'; '.join(why)}; flying dqn:{name}")
        return f"dqn:{name}"
    print(f"uavctl demo: {'; '.join(why)}; flying kmeans")
    return "kmeans"
