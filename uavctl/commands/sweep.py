"""`uavctl sweep`: grid / random search over training settings × scenarios × seeds on Ray."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from uavctl.commands._common import (
    InputError,
    check_output,
    check_planners,
    load_scenario_checked,
    make_output,
    refuse,
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", metavar="CONFIG.toml", help="sweep config (see sweeps/)")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="sweep folder, must be new or empty unless --resume (default: a fresh "
        "runs/sweep-<config name>-YYYYmmdd-HHMMSS)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep in --out (the same config): finished trials are kept",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="an existing Ray cluster (e.g. ray://host:10001 or auto); default: a local Ray",
    )
    parser.add_argument(
        "--num-cpus",
        type=int,
        default=2,
        help="local Ray only: CPUs, i.e. trials at once (default: %(default)s)",
    )


def check_resumable(out: Path, cfg: object) -> None:
    """`--resume` continues only a sweep of the same config (never mixes two sweeps)."""
    saved_path = out / "sweep.json"
    if not saved_path.is_file():
        raise InputError(f"--out {out}: holds no sweep (no sweep.json) to resume")
    try:
        saved = json.loads(saved_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"--out {out}: sweep.json unreadable: {exc}") from None
    current = json.loads(json.dumps(dict(cfg.__dict__)))  # lists, not tuples, as saved
    if saved != current:
        changed = sorted(k for k in set(saved) | set(current) if saved.get(k) != current.get(k))
        raise InputError(
            f"--out {out}: holds a sweep of another config (differs in {', '.join(changed)}); "
            "resume it with its own config or choose a new --out"
        )


def main(args: argparse.Namespace) -> int:
    from uavctl.distributed import RayMissingError
    from uavctl.sweep import SweepError, load_config, run_sweep

    try:
        try:
            cfg = load_config(args.config)
        except SweepError as exc:
            raise InputError(f"CONFIG {exc}") from None
        for scenario_name in cfg.scenarios:  # every trial's inputs, before Ray starts
            try:
                check_planners(cfg.eval_planners, load_scenario_checked(scenario_name))
            except InputError as exc:
                raise InputError(f"CONFIG {args.config}: {exc}") from None
        if args.num_cpus < 1:
            raise InputError(f"--num-cpus {args.num_cpus}: must be ≥ 1")
        if args.resume:
            if args.out is None:
                raise InputError("--resume: needs --out DIR, the sweep to continue")
            check_resumable(args.out, cfg)
            out = args.out
        else:
            check_output(args.out)
            out = make_output(args.out, f"sweep-{cfg.name}")
    except InputError as exc:
        return refuse("sweep", exc)
    try:
        summary = run_sweep(cfg, out, args.address, args.num_cpus, resume=args.resume)
    except RayMissingError as exc:
        print(f"uavctl sweep: {exc}", file=sys.stderr)
        return 2
    except (SweepError, ValueError, FileNotFoundError) as exc:
        print(f"uavctl sweep: {exc}", file=sys.stderr)
        return 2
    stopped = f", {summary['stopped']} stopped early" if summary.get("stopped") else ""
    done = f"{summary['completed']}/{summary['trials']} trials complete{stopped}"
    print(f"{done}; table: {out}/table.md")
    if summary["best"]:
        b = summary["best"]
        print(f"best: {b['setting_id']} ({b['sum_rate_bps'] / 1e6:.2f} Mbit/s) → {b['bundle']}")
    # a trial stopped early by ASHA is a finished trial, not a failure
    return 0 if summary["completed"] + summary.get("stopped", 0) == summary["trials"] else 1
