"""`uavctl eval`: compare planners on a scenario without flight simulation."""

from __future__ import annotations

import argparse

from uavctl.commands._common import (
    PLANNER_HELP,
    InputError,
    add_instants,
    add_out,
    add_scenario,
    add_seed,
    check_instants,
    check_output,
    check_planners,
    load_scenario_checked,
    make_output,
    refuse,
)


def configure(parser: argparse.ArgumentParser) -> None:
    add_scenario(parser)
    parser.add_argument(
        "--planner",
        action="append",
        dest="planners",
        metavar="SPEC",
        help=f"planner to run, repeatable: {PLANNER_HELP} (default: off fixed kmeans exhaustive, "
        "plus the shipped dqn:paper-dqn and dqn:dqn-grid)",
    )
    add_instants(parser)
    add_seed(parser)
    add_out(parser, "eval")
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
    from uavctl.resources import shipped_policy

    for bundle in ("paper-dqn", "dqn-grid"):
        if shipped_policy(bundle) is not None:
            specs.append(f"dqn:{bundle}")
    return specs


def main(args: argparse.Namespace) -> int:
    import numpy as np

    from uavctl.evaluation import run_evaluation, write_outputs

    try:
        scenario = load_scenario_checked(args.scenario)
        check_instants(args.instants, scenario)
        if args.workers < 0:
            raise InputError(f"--workers {args.workers}: must be ≥ 0 (0: serial, no Ray)")
        specs = args.planners or default_planners()
        if getattr(args, "backend", None):
            specs = [f"exhaustive:{args.backend}" if s == "exhaustive" else s for s in specs]
        check_planners(specs, scenario)
        check_output(args.out)
    except InputError as exc:
        return refuse("eval", exc)
    try:
        if getattr(args, "workers", 0):
            from uavctl.distributed import RayMissingError, run_evaluation_distributed

            try:
                result = run_evaluation_distributed(
                    scenario, specs, args.instants, args.seed, args.workers, args.address
                )
            except RayMissingError as exc:
                return refuse("eval", exc)
        else:
            result = run_evaluation(
                scenario, specs, args.instants, args.seed, progress=not args.no_progress
            )
    except (ValueError, FileNotFoundError) as exc:
        return refuse("eval", exc)
    try:
        out = make_output(args.out, "eval")
    except InputError as exc:  # appeared while the evaluation ran
        return refuse("eval", exc)
    paths = write_outputs(result, out)
    print(f"scenario {scenario.name} ({scenario.content_hash[:12]}), {result.instants} instants")
    for trace in result.traces:
        median_ms = 1e3 * float(np.median(trace.decision_s))
        print(
            f"  {trace.label:>22}: mean sum rate {trace.mean_sum_rate_bps / 1e6:9.2f} Mbit/s, "
            f"decision median {median_ms:8.3f} ms"
        )
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0
