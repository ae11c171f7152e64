"""`uavctl run`: fly a planner's decisions on MAVLink vehicles; record what they report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uavctl.mavlink.profiles import PROFILES

DEFAULT_TAKEOFF_TIMEOUT_S = 180.0
DEFAULT_TRANSIT_TIMEOUT_S = 300.0


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario", default="scenarios/paper.toml", help="scenario file (default: %(default)s)"
    )
    parser.add_argument(
        "--planner",
        default="kmeans",
        metavar="SPEC",
        help="fixed, kmeans, exhaustive, off or dqn:PATH (default: %(default)s)",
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
    parser.add_argument(
        "--instants", type=int, default=None, help="horizon in instants (default: the scenario's T)"
    )
    parser.add_argument(
        "--flavour",
        choices=[str(f) for f in PROFILES],
        default=None,
        help="autopilot convention (default: detected from HEARTBEAT.autopilot)",
    )
    parser.add_argument(
        "--signing-key", type=Path, default=None, help="MAVLink 2 signing key file (64 hex chars)"
    )
    parser.add_argument(
        "--land", action="store_true", help="land at the end (default: hold in the air)"
    )
    parser.add_argument("--out", type=Path, required=True, help="run directory, e.g. runs/NAME")
    parser.add_argument(
        "--setpoint-rate-hz", type=float, default=20.0, help="setpoint stream rate (wall clock)"
    )
    parser.add_argument(
        "--heartbeat-timeout-s", type=float, default=15.0, help="wait for first heartbeats (wall)"
    )
    parser.add_argument(
        "--lost-timeout-s",
        type=float,
        default=3.0,
        help="a vehicle silent this long (wall) is marked lost (default: %(default)s)",
    )
    parser.add_argument(
        "--takeoff-timeout-s",
        type=float,
        default=DEFAULT_TAKEOFF_TIMEOUT_S,
        help="wall seconds for the climb to the working altitude (default: %(default)s)",
    )
    parser.add_argument(
        "--transit-timeout-s",
        type=float,
        default=DEFAULT_TRANSIT_TIMEOUT_S,
        help="wall seconds for the flight to the initial positions (default: %(default)s); a "
        "vehicle out of its position mode or not moving is reported within seconds anyway",
    )
    parser.add_argument("--no-live", action="store_true", help="no live progress view")
    parser.add_argument(
        "--seed", type=int, default=None, help="walk and fading seed (default: the scenario's)"
    )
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
        "updates_per_instant, learning_starts, budget_ms_per_instant, batch_size, …)",
    )


def main(args: argparse.Namespace) -> int:
    from uavctl.controller import LearnConfig, RunConfig, run_controller
    from uavctl.mavlink import Flavour
    from uavctl.scenario import ScenarioError

    learn: LearnConfig | None = None
    if args.learn:
        from uavctl.train.online import parse_overrides  # lazy: only with --learn

        try:
            overrides = parse_overrides(args.learn_set)
        except ValueError as exc:
            print(f"uavctl run: {exc}", file=sys.stderr)
            return 2
        learn = LearnConfig(
            out_dir=args.learn_out or args.out / "learned-policy",
            every_k_instants=args.learn_every_k,
            overrides=overrides,
            command=["uavctl", *sys.argv[1:]],
        )
    elif args.learn_set or args.learn_out or args.learn_every_k:
        print("uavctl run: --learn-* options need --learn", file=sys.stderr)
        return 2
    config = RunConfig(
        scenario_path=Path(args.scenario),
        planner_spec=args.planner,
        vehicles=list(args.vehicles),
        out_dir=args.out,
        instants=args.instants,
        flavour=None if args.flavour is None else Flavour(args.flavour),
        signing_key=args.signing_key,
        land_at_end=args.land,
        setpoint_rate_hz=args.setpoint_rate_hz,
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
