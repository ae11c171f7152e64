"""`uavctl policies`: the shipped policy bundles (by bare name: `--planner dqn:paper-dqn`)."""

from __future__ import annotations

import argparse
import json
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--paths", action="store_true", help="print only the folder of each (default: a table)"
    )


def main(args: argparse.Namespace) -> int:
    from uavctl.resources import shipped_policies

    shipped = shipped_policies()
    if not shipped:
        print("uavctl policies: this installation ships no policy bundles", file=sys.stderr)
        return 1
    width = max(len(name) for name in shipped)  # the names in one column
    for name, path in shipped.items():
        if args.paths:
            print(path)
            continue
        try:
            doc = json.loads((path / "policy.json").read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            print(f"{name:<{width}} INVALID policy.json: {exc}")
            continue
        scenario = doc.get("scenario", {})
        scenario_name = scenario.get("name", "?") if isinstance(scenario, dict) else scenario
        obs = doc.get("observation", {})
        ranges = doc.get("trained_ranges")
        fleet = (  # a fleet-agnostic bundle flies any fleet inside its trained ranges
            f"{ranges['n_uavs'][0]}–{ranges['n_uavs'][1]} UAVs"
            if isinstance(ranges, dict) and isinstance(ranges.get("n_uavs"), list)
            else f"{doc.get('n_uavs', '?')} UAVs"
        )
        ensemble = doc.get("ensemble")
        members = ensemble.get("members") if isinstance(ensemble, dict) else None
        merged = f", {len(members)} members merged" if isinstance(members, list) else ""
        guard = doc.get("action_filter")
        if isinstance(guard, dict):
            scale = " × 4/M" if obs.get("encoding") == "ego-set" else ""  # fleet-scaled gains
            merged += (
                f", moves within {guard.get('max_loss_pct', '?')} points{scale} of the best gain"
            )
            if guard.get("max_scored_links") is not None:
                merged += f" up to {guard['max_scored_links']:,} scored links (UAVs × 5 × UEs)"
        print(
            f"{name:<{width}} preset {doc.get('preset', '?')}, {fleet}, "
            f"scenario {scenario_name}, encoding {obs.get('encoding', '?')} "
            f"v{obs.get('version', '?')}{merged}  {path}"
        )
    return 0
