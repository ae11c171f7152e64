"""`uavctl eval`: compare planners on a scenario without flight simulation."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    from uavctl.planners.registry import add_planner_list, planner_choices

    add_planner_list(parser)
    parser.add_argument(
        "--scenario", default="scenarios/paper.toml", help="scenario file (default: %(default)s)"
    )
    parser.add_argument(
        "--planner",
        action="append",
        dest="planners",
        metavar="SPEC",
        help=f"planner to run, repeatable: {planner_choices()} (listed below; default: off "
        "fixed kmeans exhaustive, plus dqn:policies/paper-dqn when shipped)",
    )
    parser.add_argument(
        "--instants", type=int, default=None, help="horizon in instants (default: the scenario's T)"
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="walk and fading seed (default: the scenario's seeds)",
    )
    parser.add_argument(
        "--out", default="runs/eval", help="output directory (default: %(default)s)"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.add_argument(
        "--workers",
        type=int,
        default=0,
        metavar="N",
        help="split the horizon of exhaustive/local/kmeans over N Ray workers; same results "
        "as serial (needs `pip install 'uavctl[ray]'`; default: serial, no Ray)",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="with --workers: an existing Ray cluster (e.g. ray://host:10001 or auto); "
        "default: a local Ray with N CPUs",
    )
    parser.add_argument(
        "--backend",
        choices=("auto", "numba", "numpy", "torch"),
        default=None,
        help="exhaustive search backend: torch runs it batched on torch tensors (CUDA when "
        "present); same as --planner exhaustive:BACKEND (default: auto)",
    )


def default_planners() -> list[str]:
    specs = ["off", "fixed", "kmeans", "exhaustive"]
    for bundle in ("policies/paper-dqn", "policies/dqn-grid"):
        if (Path(bundle) / "policy.json").exists():
            specs.append(f"dqn:{bundle}")
    return specs


def main(args: argparse.Namespace) -> int:
    import numpy as np

    from uavctl.evaluation import run_evaluation, write_outputs
    from uavctl.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"uavctl eval: {exc}", file=sys.stderr)
        return 2
    specs = args.planners or default_planners()
    if getattr(args, "backend", None):
        specs = [f"exhaustive:{args.backend}" if s == "exhaustive" else s for s in specs]
    try:
        if getattr(args, "workers", 0):
            from uavctl.distributed import RayMissingError, run_evaluation_distributed

            try:
                result = run_evaluation_distributed(
                    scenario, specs, args.instants, args.seed, args.workers, args.address
                )
            except RayMissingError as exc:
                print(f"uavctl eval: {exc}", file=sys.stderr)
                return 2
        else:
            result = run_evaluation(
                scenario, specs, args.instants, args.seed, progress=not args.no_progress
            )
    except (ValueError, FileNotFoundError) as exc:
        print(f"uavctl eval: {exc}", file=sys.stderr)
        return 2
    paths = write_outputs(result, args.out)
    print(f"scenario {scenario.name} ({scenario.content_hash[:12]}), {result.instants} instants")
    for trace in result.traces:
        median_ms = 1e3 * float(np.median(trace.decision_s))
        print(
            f"  {trace.label:>22}: mean sum rate {trace.mean_sum_rate_bps / 1e6:9.2f} Mbit/s, "
            f"decision median {median_ms:8.3f} ms"
        )
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0
