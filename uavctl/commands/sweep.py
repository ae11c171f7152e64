"""`uavctl sweep`: grid / random search over training settings × scenarios × seeds on Ray."""

from __future__ import annotations

import argparse
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", metavar="CONFIG.toml", help="sweep config (see sweeps/)")
    parser.add_argument(
        "--out", default=None, help="output directory (default: runs/sweeps/<config name>)"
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


def main(args: argparse.Namespace) -> int:
    from uavctl.distributed import RayMissingError
    from uavctl.sweep import SweepError, load_config, run_sweep

    try:
        cfg = load_config(args.config)
    except SweepError as exc:
        print(f"uavctl sweep: {exc}", file=sys.stderr)
        return 2
    out = args.out or f"runs/sweeps/{cfg.name}"
    try:
        summary = run_sweep(cfg, out, args.address, args.num_cpus)
    except RayMissingError as exc:
        print(f"uavctl sweep: {exc}", file=sys.stderr)
        return 2
    except (SweepError, ValueError, FileNotFoundError) as exc:
        print(f"uavctl sweep: {exc}", file=sys.stderr)
        return 2
    print(f"{summary['completed']}/{summary['trials']} trials complete; table: {out}/table.md")
    if summary["best"]:
        b = summary["best"]
        print(f"best: {b['setting_id']} ({b['sum_rate_bps'] / 1e6:.2f} Mbit/s) → {b['bundle']}")
    return 0 if summary["completed"] == summary["trials"] else 1
