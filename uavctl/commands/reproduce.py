"""`uavctl reproduce`: the paper's Fig. 3, 4, 5 and Table I from the shipped policies."""

from __future__ import annotations

import argparse
import sys

from uavctl.commands._common import (
    InputError,
    add_out,
    add_scenario,
    add_seed,
    check_instants,
    check_output,
    check_planners,
    check_positive,
    load_scenario_checked,
    make_output,
    refuse,
)


def configure(parser: argparse.ArgumentParser) -> None:
    add_scenario(parser)
    parser.add_argument(
        "--instants",
        type=int,
        default=None,
        metavar="N",
        help="horizon, 1 … T (default: the scenario's T; the exhaustive search takes ~0.5–1 s a "
        "decision)",
    )
    add_seed(parser, several=True)
    parser.add_argument(
        "--bundle",
        action="append",
        dest="bundles",
        default=None,
        metavar="NAME|DIR",
        help="policy bundles, repeatable: shipped names (`uavctl policies`) or folders "
        "(default: paper-dqn dqn-grid)",
    )
    parser.add_argument(
        "--train",
        action="store_true",
        help="train both presets from scratch first (into OUT/train, bundles in OUT/policies)",
    )
    parser.add_argument(
        "--train-episodes",
        type=int,
        default=None,
        metavar="N",
        help="episodes per preset with --train (default: as many as the shipped bundle had)",
    )
    add_out(parser, "reproduce", "output folder (report.md there)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")


def main(args: argparse.Namespace) -> int:
    from uavctl.reproduce import DEFAULT_BUNDLES, ReproduceConfig, reproduce
    from uavctl.resources import resolve_policy
    from uavctl.scenario import ScenarioError

    try:
        scenario = load_scenario_checked(args.scenario)
        check_instants(args.instants, scenario)
        if args.train_episodes is not None and not args.train:
            raise InputError("--train-episodes: needs --train")
        check_positive(args.train_episodes, "--train-episodes", integer=True)
        bundles = list(args.bundles or DEFAULT_BUNDLES)
        if not args.train:
            specs = []
            for b in bundles:
                try:
                    specs.append(f"dqn:{resolve_policy(b)}")
                except ValueError as exc:
                    raise InputError(f"--bundle {b}: {exc}") from None
            check_planners(specs, scenario)
        check_output(args.out)
        out = make_output(args.out, "reproduce")
    except InputError as exc:
        return refuse("reproduce", exc)
    config = ReproduceConfig(
        out_dir=out,
        scenario=args.scenario,
        instants=args.instants,
        seeds=args.seeds,
        bundles=bundles,
        train=args.train,
        train_episodes=args.train_episodes,
        progress=not args.no_progress,
        command=["uavctl", "reproduce", *sys.argv[2:]] if len(sys.argv) > 1 else [],
    )
    try:
        result = reproduce(config)
    except (ScenarioError, ValueError, FileNotFoundError) as exc:
        print(f"uavctl reproduce: {exc}", file=sys.stderr)
        return 2
    for row in result.results["table1"]:
        paper = row["paper_ms"]
        print(
            f"  {row['method']:>18}: {row['mean_sum_rate_bps'] / 1e6:8.1f} Mbit/s, decision "
            f"{row['decision_ms_mean']:9.3f} ms (paper {'—' if paper is None else f'{paper:g}'})"
        )
    print(f"report: {result.report}")
    return 0
