"""`uavctl run`: fly a planner's decisions on MAVLink vehicles; record what they report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uavctl.commands._common import (
    InputError,
    add_instants,
    add_out,
    add_scenario,
    add_seed,
    check_instants,
    check_output,
    check_planners,
    check_positive,
    check_vehicle_url,
    load_scenario_checked,
    make_output,
    refuse,
)
from uavctl.mavlink.profiles import PROFILES

# defaults of uavctl.controller, repeated here so that --help needs no controller import
SETPOINT_RATE_HZ = 20.0
HEARTBEAT_TIMEOUT_S = 15.0
LOST_TIMEOUT_S = 3.0
TAKEOFF_TIMEOUT_S = 180.0
TRANSIT_TIMEOUT_S = 300.0
SETPOINT_MODES = ("step", "trajectory")
TRAJECTORY_LEAD_S = 0.6


def configure(parser: argparse.ArgumentParser) -> None:
    from uavctl.planners.registry import add_planner_list, planner_choices

    add_planner_list(parser)
    add_scenario(parser)
    parser.add_argument(
        "--planner",
        default="kmeans",
        metavar="SPEC",
        help=f"the planner flown: {planner_choices()} (listed below)",
    )
    parser.add_argument(
        "--vehicle",
        action="append",
        dest="vehicles",
        required=True,
        metavar="URL",
        help="pymavlink URL of one vehicle, repeatable, in UAV order: udpin:0.0.0.0:14540, or "
        "URL#SYSID for several vehicles on one URL",
    )
    add_instants(parser)
    parser.add_argument(
        "--flavour",
        choices=[str(f) for f in PROFILES],
        default=None,
        help="autopilot convention (default: detected from HEARTBEAT.autopilot)",
    )
    parser.add_argument(
        "--signing-key",
        type=Path,
        default=None,
        help="MAVLink 2 signing key file (64 hex chars) (default: unsigned)",
    )
    parser.add_argument(
        "--land", action="store_true", help="land at the end (default: hold in the air)"
    )
    add_out(parser, "run", "run directory")
    parser.add_argument(
        "--setpoint-rate-hz",
        type=float,
        default=SETPOINT_RATE_HZ,
        metavar="HZ",
        help="setpoint stream rate per vehicle, Hz of wall-clock time",
    )
    parser.add_argument(
        "--setpoints",
        choices=SETPOINT_MODES,
        default=SETPOINT_MODES[0],
        help="step: the setpoint itself, the autopilot brakes to it; trajectory: a hop that "
        "continues a vehicle's motion is streamed as position + velocity feed-forward along a "
        "profile within the vehicle's own acceleration limit (read from it; a vehicle that does "
        "not answer gets step setpoints), the others as the setpoint (docs/controller.md)",
    )
    parser.add_argument(
        "--trajectory-lead-s",
        type=float,
        default=TRAJECTORY_LEAD_S,
        metavar="S",
        help="trajectories are sampled this far ahead of the vehicle clock (vehicle s): the "
        "autopilot's response lag",
    )
    parser.add_argument(
        "--heartbeat-timeout-s",
        type=float,
        default=HEARTBEAT_TIMEOUT_S,
        metavar="S",
        help="wait this long (wall-clock s) for every vehicle's first HEARTBEAT",
    )
    parser.add_argument(
        "--lost-timeout-s",
        type=float,
        default=LOST_TIMEOUT_S,
        metavar="S",
        help="a vehicle silent this long (wall-clock s) is marked lost",
    )
    parser.add_argument(
        "--takeoff-timeout-s",
        type=float,
        default=TAKEOFF_TIMEOUT_S,
        help="wall seconds for the climb to the working altitude (default: %(default)s)",
    )
    parser.add_argument(
        "--transit-timeout-s",
        type=float,
        default=TRANSIT_TIMEOUT_S,
        help="wall seconds for the flight to the initial positions (default: %(default)s); a "
        "vehicle out of its position mode or not moving is reported within seconds anyway",
    )
    parser.add_argument("--no-live", action="store_true", help="no live progress view")
    parser.add_argument(
        "--fly-unfenced",
        action="store_true",
        help="fly a vehicle that refuses the area geofence (default: report it and stop)",
    )
    add_seed(parser)
    learn = parser.add_argument_group("online learning (dqn:PATH planners)")
    learn.add_argument(
        "--learn",
        action="store_true",
        help="keep learning while flying: replay + target net + ε-greedy from the bundle's "
        "training settings, rewards from the reported positions",
    )
    learn.add_argument(
        "--learn-every-k",
        type=int,
        default=0,
        metavar="N",
        help="also write the learned bundle every N instants (default: only at the end)",
    )
    learn.add_argument(
        "--learn-out",
        type=Path,
        default=None,
        metavar="DIR",
        help="learned bundle directory (default: OUT/learned-policy)",
    )
    learn.add_argument(
        "--learn-set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="override a learning setting, repeatable (epsilon, learning_rate, "
        "updates_per_instant, learning_starts, budget_ms_per_instant, batch_size, …) "
        "(default: the bundle's training settings)",
    )


def main(args: argparse.Namespace) -> int:
    from uavctl.controller import LearnConfig, RunConfig, run_controller
    from uavctl.mavlink import Flavour
    from uavctl.scenario import ScenarioError

    try:
        scenario = load_scenario_checked(args.scenario)
        check_instants(args.instants, scenario)
        for url in args.vehicles:
            check_vehicle_url(url)
        if len(args.vehicles) != scenario.n_uavs:
            raise InputError(
                f"--vehicle: {len(args.vehicles)} given, the scenario {scenario.name} has "
                f"{scenario.n_uavs} UAVs (one --vehicle each, in UAV order)"
            )
        check_positive(args.setpoint_rate_hz, "--setpoint-rate-hz")
        if not 0 <= args.trajectory_lead_s <= 2:
            raise InputError(f"--trajectory-lead-s {args.trajectory_lead_s}: must be in [0, 2]")
        check_positive(args.heartbeat_timeout_s, "--heartbeat-timeout-s")
        check_positive(args.lost_timeout_s, "--lost-timeout-s")
        check_positive(args.takeoff_timeout_s, "--takeoff-timeout-s")
        check_positive(args.transit_timeout_s, "--transit-timeout-s")
        if args.signing_key is not None and not args.signing_key.is_file():
            raise InputError(f"--signing-key {args.signing_key}: no such file")
        check_planners([args.planner], scenario)
        check_output(args.out)
        if args.learn_out is not None:
            check_output(args.learn_out, "--learn-out")
    except InputError as exc:
        return refuse("run", exc)
    learn: LearnConfig | None = None
    overrides: dict = {}
    try:
        if args.learn:
            from uavctl.train.online import parse_overrides  # lazy: only with --learn

            try:
                overrides = parse_overrides(args.learn_set)
            except ValueError as exc:
                raise InputError(f"--learn-set: {exc}") from None
            if not args.planner.startswith("dqn:"):
                raise InputError(f"--learn: needs a dqn:NAME|DIR planner, got {args.planner}")
            if args.learn_every_k < 0:
                raise InputError(f"--learn-every-k {args.learn_every_k}: must be ≥ 0")
        elif args.learn_set or args.learn_out or args.learn_every_k:
            raise InputError("--learn-set/--learn-out/--learn-every-k: need --learn")
        args.out = make_output(args.out, "run")
    except InputError as exc:
        return refuse("run", exc)
    if args.learn:
        learn = LearnConfig(
            out_dir=args.learn_out or args.out / "learned-policy",
            every_k_instants=args.learn_every_k,
            overrides=overrides,
            command=["uavctl", *sys.argv[1:]],
        )
    config = RunConfig(
        # the file a shipped name (`--scenario paper`) stands for, from any folder
        scenario_path=scenario.path if scenario.path is not None else Path(args.scenario),
        planner_spec=args.planner,
        vehicles=list(args.vehicles),
        out_dir=args.out,
        instants=args.instants,
        flavour=None if args.flavour is None else Flavour(args.flavour),
        signing_key=args.signing_key,
        land_at_end=args.land,
        require_fence=not args.fly_unfenced,
        setpoint_rate_hz=args.setpoint_rate_hz,
        setpoints=args.setpoints,
        trajectory_lead_s=args.trajectory_lead_s,
        heartbeat_timeout_s=args.heartbeat_timeout_s,
        lost_timeout_s=args.lost_timeout_s,
        takeoff_timeout_s=args.takeoff_timeout_s,
        transit_timeout_s=args.transit_timeout_s,
        live=not args.no_live,
        seed=args.seed,
        learn=learn,
    )
    try:
        result = run_controller(config)
    except (ScenarioError, ValueError) as exc:
        print(f"uavctl run: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # one line, never a traceback; summary.json says it is incomplete
        print(
            f"uavctl run: {abort_line(exc)}\nrun directory (incomplete): {args.out}",
            file=sys.stderr,
        )
        return 1
    s = result.summary
    mean = s["mean_sum_rate_bps"]
    mean_text = "n/a" if mean is None else f"{mean / 1e9:.3f} Gbit/s"
    state = "completed" if s["completed"] else f"interrupted ({s['reason']})"
    print(
        f"run {state}: {s['instants_completed']}/{s['instants_requested']} instants, "
        f"mean sum rate {mean_text}\nrun directory: {result.out_dir}"
    )
    return 0 if s["completed"] else 130


def abort_line(exc: BaseException) -> str:
    """One line for an aborted run: known failures by their message, others with their type."""
    from uavctl.controller import RunAbortedError, VehicleStalledError
    from uavctl.mavlink import LinkError

    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, RunAbortedError | VehicleStalledError | LinkError | TimeoutError):
        return f"aborted: {text}"
    return f"aborted: {type(exc).__name__}: {text}"
