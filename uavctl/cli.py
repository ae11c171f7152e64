"""The `uavctl` command line: parses arguments and dispatches to the module that does the work.

Each subcommand lives in `uavctl/commands/<name>.py` and exposes two functions:
`configure(parser: argparse.ArgumentParser) -> None` and `main(args: argparse.Namespace) -> int`.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> (module, one-line help). Command modules keep their heavy imports (torch, jsbsim)
# inside main(), so building the parser stays fast.
COMMANDS: dict[str, tuple[str, str]] = {
    "eval": ("uavctl.commands.eval", "compare planners on a scenario (no flight simulation)"),
    "train": ("uavctl.commands.train", "train DQN movement policies (presets paper, dqn-grid)"),
    "export": ("uavctl.commands.export", "turn a training checkpoint into a policy bundle"),
    "bundle": ("uavctl.commands.bundle", "verify / measure a policy bundle's recorded results"),
    "sim": ("uavctl.commands.sim", "run JSBSim-simulated UAVs as MAVLink vehicles (flight_sim)"),
    "run": ("uavctl.commands.run", "fly a planner on MAVLink vehicles, score reported positions"),
    "demo": ("uavctl.commands.demo", "flight_sim + controller on the paper scenario, then plots"),
    "replay": ("uavctl.commands.replay", "re-score a recorded run or tlog; planners on its users"),
    "reproduce": ("uavctl.commands.reproduce", "the paper's figures and Table I in one report"),
    "sweep": ("uavctl.commands.sweep", "grid/random search of training settings on Ray"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uavctl",
        description="Move a fleet of UAV base stations so that ground users get the best sum rate.",
    )
    from uavctl import __version__

    parser.add_argument("--version", action="version", version=f"uavctl {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module_name, help_text) in COMMANDS.items():
        sub = subparsers.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(_module=module_name)
        importlib.import_module(module_name).configure(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    module = importlib.import_module(args._module)
    try:
        return int(module.main(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
