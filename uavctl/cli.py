"""The `uavctl` command line: parses arguments and dispatches to the module that does the work.

Each subcommand lives in `uavctl/commands/<name>.py` and exposes two functions:
`configure(parser: argparse.ArgumentParser) -> None` and `main(args: argparse.Namespace) -> int`.
A command in `OWN_ARGV` parses its own arguments instead: `main_argv(argv: list[str]) -> int`
gets everything after its name (`train`: tyro builds the flags from its dataclasses).

Conventions shared by every subcommand (README, "Command-line conventions"):
`--scenario NAME|FILE`, `--planner SPEC` (repeatable where several are compared), `--seed S`
(one or more where a command averages), `--instants N`, `--out DIR` (a new folder; default a fresh
`runs/<command>-<time>`; an existing non-empty folder is refused, `--resume` where supported),
`--no-progress` / `--no-live`. Every option's help shows its default and unit.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> (module, one-line help). Command modules keep their heavy imports (torch, jsbsim)
# inside main(), so building the parser stays fast.
COMMANDS: dict[str, tuple[str, str]] = {
    "eval": ("uavctl.commands.eval", "compare planners on a scenario (no flight simulation)"),
    "train": ("uavctl.commands.train", "train DQN movement policies (paper, dqn-grid, dqn-fleet)"),
    "export": ("uavctl.commands.export", "turn a training checkpoint into a policy bundle"),
    "bundle": ("uavctl.commands.bundle", "verify / measure a policy bundle's recorded results"),
    "sim": ("uavctl.commands.sim", "run JSBSim-simulated UAVs as MAVLink vehicles (flight_sim)"),
    "run": ("uavctl.commands.run", "fly a planner on MAVLink vehicles, score reported positions"),
    "demo": ("uavctl.commands.demo", "flight_sim + controller on the paper scenario, then plots"),
    "replay": ("uavctl.commands.replay", "re-score a recorded run or tlog; planners on its users"),
    "reproduce": ("uavctl.commands.reproduce", "the paper's figures and Table I in one report"),
    "sweep": ("uavctl.commands.sweep", "grid/random search of training settings on Ray"),
    "scenarios": ("uavctl.commands.scenarios", "list the shipped scenarios (use them by name)"),
    "policies": ("uavctl.commands.policies", "list the shipped policy bundles (use them by name)"),
}

# commands whose module parses its own arguments (`main_argv`); argparse only lists them
OWN_ARGV = frozenset({"train"})

EXIT_USAGE = 2  # bad input: argparse's own status, used by every command for refused input


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Appends `(default: X)` to an option's help unless the text already says its default.

    On/off flags (store_true) need none; an option whose default is None must say in words what
    happens without it (a test checks every subcommand).
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if "default" in text or not action.option_strings:
            return text
        if action.default in (None, False, argparse.SUPPRESS) or action.nargs == 0:
            return text
        default = action.default
        if isinstance(default, list | tuple):
            default = " ".join(str(v) for v in default)
        return f"{text} (default: {str(default).replace('%', '%%')})"


class _VersionAction(argparse.Action):
    """`--version`: asks git only when used, not on every parse."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)  # type: ignore[arg-type]

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        from uavctl.revision import version_text

        print(version_text())
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uavctl",
        description="Move a fleet of UAV base stations so that ground users get the best sum rate.",
    )
    parser.add_argument(
        "--version",
        action=_VersionAction,
        help="print the version (and the git revision in a checkout) and exit",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module_name, help_text) in COMMANDS.items():
        sub = subparsers.add_parser(
            name, help=help_text, description=help_text, formatter_class=DefaultsHelpFormatter
        )
        sub.set_defaults(_module=module_name)
        if name in OWN_ARGV:  # `uavctl NAME …` never reaches this parser (main() hands it over)
            continue
        importlib.import_module(module_name).configure(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    raw = list(sys.argv[1:] if argv is None else argv)
    if raw and raw[0] in OWN_ARGV:
        module = importlib.import_module(COMMANDS[raw[0]][0])
        run = lambda: module.main_argv(raw[1:])  # noqa: E731
    else:
        args = build_parser().parse_args(raw)
        module = importlib.import_module(args._module)
        run = lambda: module.main(args)  # noqa: E731
    try:
        return int(run() or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
