"""What every subcommand shares: the same flags (one vocabulary) and the checks run before any work.

A refused input is one line `uavctl CMD: FLAG VALUE: why` on stderr and exit status 2, with
nothing written (`InputError`). The flags:

- `--scenario NAME|FILE` — a shipped scenario by name (`uavctl scenarios`) or a file.
- `--planner SPEC` — any planner of the registry (`uavctl.planners.registry`; `--help` lists them).
- `--instants N` — horizon in instants, 1 … the scenario's T (default T).
- `--seed S` — walk + fading seed, ≥ 0 (`S …` where a command averages over several).
- `--out DIR` — a new folder for the result; default a fresh `runs/<command>-<time>`; a folder
  that holds anything, or one that could not be created, is refused (`uavctl.io.check_output_dir`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

EXIT_USAGE = 2


class InputError(ValueError):
    """Bad input found before any work: the message names the flag or file and the value."""


def refuse(command: str, exc: BaseException | str) -> int:
    """Print the one-line refusal and return exit status 2."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
    print(f"uavctl {command}: {text}", file=sys.stderr)
    return EXIT_USAGE


# --- flags ---------------------------------------------------------------------------------------


def add_scenario(parser: argparse.ArgumentParser, default: str | None = "paper") -> None:
    parser.add_argument(
        "--scenario",
        default=default,
        metavar="NAME|FILE",
        help="shipped scenario by name (`uavctl scenarios`) or a scenario file"
        + (f" (default: {default})" if default else ""),
    )


def add_instants(parser: argparse.ArgumentParser | Any) -> None:
    parser.add_argument(
        "--instants",
        type=int,
        default=None,
        metavar="N",
        help="horizon in instants, 1 … T (default: the scenario's T)",
    )


class _SeedAction(argparse.Action):
    """Stores `--seed S …`, refusing a negative seed at once in the one-line form of `refuse`.

    numpy's seeds are non-negative; without this a negative one is found only when the run has
    started, in numpy's words. (An argparse `type` error would print the usage block as well.)
    """

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        for value in values if isinstance(values, list) else [values]:
            if value < 0:
                parser.exit(
                    EXIT_USAGE,
                    f"{parser.prog}: {option_string} {value}: must be ≥ 0 (seeds are "
                    "non-negative integers)\n",
                )
        setattr(namespace, self.dest, values)


def add_seed(parser: argparse.ArgumentParser, *, several: bool = False) -> None:
    if several:
        parser.add_argument(
            "--seed",
            "--seeds",  # deprecated spelling (0.1.0), kept as an alias
            dest="seeds",
            type=int,
            nargs="+",
            action=_SeedAction,
            default=None,
            metavar="S",
            help="walk + fading seeds, one evaluation each, averaged (default: the scenario's)",
        )
    else:
        parser.add_argument(
            "--seed",
            type=int,
            action=_SeedAction,
            default=None,
            metavar="S",
            help="walk + fading seed (default: the scenario's seeds)",
        )


def add_out(parser: argparse.ArgumentParser, command: str, what: str = "output folder") -> None:
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help=f"{what}, must be new or empty (default: a fresh runs/{command}-YYYYmmdd-HHMMSS)",
    )


def add_no_progress(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


# --- checks --------------------------------------------------------------------------------------


def load_scenario_checked(name_or_path: str | Path) -> Scenario:
    from uavctl.scenario import ScenarioError, load_scenario

    try:
        return load_scenario(name_or_path)
    except ScenarioError as exc:
        raise InputError(f"--scenario {exc}") from None  # the message starts with the file


def check_instants(instants: int | None, scenario: Scenario, flag: str = "--instants") -> int:
    """The horizon: 1 … T (the scenario's mobility and schedule are defined for T instants)."""
    if instants is None:
        return scenario.instants
    if instants < 1:
        raise InputError(f"{flag} {instants}: must be ≥ 1")
    if instants > scenario.instants:
        raise InputError(
            f"{flag} {instants}: the scenario {scenario.name} has T = {scenario.instants} instants"
        )
    return instants


def check_positive(value: float | None, flag: str, *, integer: bool = False) -> None:
    if value is None:
        return
    if not value > 0:  # also NaN
        raise InputError(f"{flag} {value:g}: must be {'an integer ' if integer else ''}> 0")


def check_planners(specs: Sequence[str], scenario: Scenario) -> None:
    """Build every planner once (bundles loaded, names checked) before the first instant."""
    from uavctl.planners import make_planner, planning_context

    context = planning_context(scenario)
    for spec in specs:
        try:  # the registry checks names and arguments (e.g. exhaustive:BACKEND) itself
            make_planner(spec, context, scenario)
        except (ValueError, FileNotFoundError, OSError) as exc:
            text = str(exc)  # a planner's own message often starts with its spec: say it once
            if text.startswith(f"{spec}: "):
                text = text[len(spec) + 2 :]
            raise InputError(f"--planner {spec}: {text}") from None


def check_output(path: Path | None, flag: str = "--out") -> None:
    """Refuse an existing result, or a folder that could not be created, before any work
    (nothing is left behind: the probe that the folder can be made is removed at once)."""
    from uavctl.io import OutputDirError, check_output_dir

    if path is None:
        return
    try:  # also a folder that could not be created: found after the work, the result is lost
        check_output_dir(path, flag)
    except OutputDirError as exc:
        raise InputError(str(exc)) from None


def make_output(path: Path | None, command: str, flag: str = "--out") -> Path:
    """Create the output folder once every input is checked: `path`, or a fresh default."""
    from uavctl.io import OutputDirError, output_dir

    try:
        return output_dir(path, command, flag)
    except OutputDirError as exc:
        raise InputError(str(exc)) from None
    except OSError as exc:  # the default runs/ folder could not be made
        raise InputError(f"{flag}: cannot create an output folder ({exc})") from None


def check_checkpoint(path: str | Path, flag: str = "CHECKPOINT") -> None:
    """A training checkpoint that loads (torch, weights only) and says it is one of ours."""
    from uavctl.train.export import load_checkpoint

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{flag} {p}: no such file")
    try:
        load_checkpoint(p)
    except ValueError as exc:
        raise InputError(f"{flag} {exc}") from None
    except Exception as exc:  # torch's unpickler raises many kinds for a file that is not one
        raise InputError(
            f"{flag} {p}: not a uavctl training checkpoint (torch.load cannot read it: "
            f"{type(exc).__name__})"
        ) from None


_NETWORK_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")


def check_vehicle_url(text: str, flag: str = "--vehicle") -> None:
    """A pymavlink URL (`udpin:HOST:PORT`, `tcp:HOST:PORT`, a serial device) with `#SYSID`."""
    from uavctl.mavlink.connection import VehicleSpec

    try:
        spec = VehicleSpec.parse(text)
    except ValueError as exc:
        raise InputError(f"{flag} {text}: {exc}") from None
    url = spec.url
    scheme, sep, rest = url.partition(":")
    if sep and scheme in _NETWORK_SCHEMES:
        host, sep2, port_text = rest.rpartition(":")
        if not sep2 or not host:
            raise InputError(
                f"{flag} {text}: expected {scheme}:HOST:PORT, e.g. {scheme}:0.0.0.0:14540"
            )
        try:
            port = int(port_text)
        except ValueError:
            raise InputError(f"{flag} {text}: port {port_text!r} is not an integer") from None
        if not 1 <= port <= 65535:
            raise InputError(f"{flag} {text}: port {port} is not in 1 … 65535")
        return
    device = url.split(",", 1)[0]  # serial: /dev/ttyACM0[,BAUD] or COM3[,BAUD]
    if device.startswith("/dev/") or device.upper().startswith("COM") or Path(device).exists():
        baud = url.split(",", 1)[1] if "," in url else "57600"
        if not baud.isdigit():
            raise InputError(f"{flag} {text}: baud rate {baud!r} is not an integer")
        return
    raise InputError(
        f"{flag} {text}: not a MAVLink URL; expected udpin:HOST:PORT, udpout:HOST:PORT, "
        "tcp:HOST:PORT or a serial device (/dev/ttyACM0,57600), optionally #SYSID"
    )
