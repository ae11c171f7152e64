"""`uavctl reproduce`: the paper's Fig. 3, 4, 5 and Table I from the shipped policies."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario", type=Path, default=Path("scenarios/paper.toml"), help="(default: %(default)s)"
    )
    parser.add_argument(
        "--instants",
        type=int,
        default=None,
        help="horizon (default: the scenario's T; the exhaustive search takes ~0.5–1 s a decision)",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        metavar="SEED",
        help="walk + fading seeds, one evaluation each, averaged (default: the scenario's seeds)",
    )
    parser.add_argument(
        "--bundle",
        action="append",
        dest="bundles",
        default=None,
        metavar="DIR",
        help="policy bundles, repeatable (default: policies/paper-dqn policies/dqn-grid)",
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
        help="episodes per preset with --train (default: as many as the shipped bundle had)",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder (report.md there)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")


def main(args: argparse.Namespace) -> int:
    from uavctl.reproduce import DEFAULT_BUNDLES, ReproduceConfig, reproduce
    from uavctl.scenario import ScenarioError

    config = ReproduceConfig(
        out_dir=args.out,
        scenario=args.scenario,
        instants=args.instants,
        seeds=args.seeds,
        bundles=args.bundles or DEFAULT_BUNDLES,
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
