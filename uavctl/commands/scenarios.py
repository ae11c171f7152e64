"""`uavctl scenarios`: the shipped scenarios (usable by bare name: `--scenario paper`)."""

from __future__ import annotations

import argparse
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--paths", action="store_true", help="print only the file of each (default: a table)"
    )


def main(args: argparse.Namespace) -> int:
    from uavctl.resources import shipped_scenarios
    from uavctl.scenario import ScenarioError, load_scenario

    shipped = shipped_scenarios()
    if not shipped:
        print("uavctl scenarios: this installation ships no scenarios", file=sys.stderr)
        return 1
    for name, path in shipped.items():
        if args.paths:
            print(path)
            continue
        try:
            s = load_scenario(path)
        except ScenarioError as exc:  # a shipped file must load; say so rather than hide it
            print(f"{name:<10} INVALID: {exc}")
            continue
        print(
            f"{name:<10} {s.n_uavs} UAVs, {s.n_ues} UEs, {s.width_m:g}×{s.height_m:g} m, "
            f"T = {s.instants}  {path}"
        )
    return 0
