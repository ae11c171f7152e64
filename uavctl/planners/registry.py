"""The one registry of planners: every command (`eval`, `run`, `demo`, `replay`, `reproduce`,
Ray workers) builds its planners here from a spec string `NAME` or `NAME:ARG`.

Registering a planner is one decorator on its class, in any module of `uavctl/planners/`
(the package's modules are imported on first use, so a new file needs no other edit):

    @register_planner("greedy", "one UAV at a time onto the best grid point")
    class GreedyPlanner(PerInstantPlanner):
        def decide(self, ue_xy_m, instant): ...

A planner that takes an argument (`dqn:PATH`, `exhaustive:BACKEND`) names it with `argument=`
and builds itself in a `from_spec(context, scenario, argument)` classmethod (or the decorator's
`factory=`, same signature). A package outside uavctl can add planners through the
`uavctl.planners` entry-point group (each entry point: a module to import).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, TypeVar

from uavctl.planners.base import PerInstantPlanner, Planner, PlanningContext, PolicyPlanner

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

ENTRY_POINT_GROUP = "uavctl.planners"
# planner modules that define no planner, skipped by discovery
_NOT_PLANNER_MODULES = frozenset({"base", "registry"})

PlannerT = TypeVar("PlannerT", bound=type[Planner])
# (context, scenario or None, the spec's argument or None) → a ready planner
PlannerFactory = Callable[[PlanningContext, "Scenario | None", "str | None"], Planner]


class PlannerSpecError(ValueError):
    """An unknown planner name, or an argument it does not take."""


@dataclass(frozen=True)
class PlannerEntry:
    """One registered planner: its name, a one-line summary and how to build it."""

    name: str
    summary: str
    cls: type[Planner]
    argument: str | None = None  # metavar of `NAME:ARG`, e.g. "PATH"; None: takes no argument
    argument_required: bool = False
    choices: tuple[str, ...] = ()  # allowed arguments, when a closed set
    factory: PlannerFactory | None = None  # default: cls.from_spec, else cls(context)

    @property
    def usage(self) -> str:
        """`kmeans`, `dqn:PATH`, `exhaustive[:BACKEND]`."""
        if self.argument is None:
            return self.name
        if self.argument_required:
            return f"{self.name}:{self.argument}"
        return f"{self.name}[:{self.argument}]"

    @property
    def per_instant(self) -> bool:
        """Its decisions depend only on the UE snapshot and the instant (the horizon splits)."""
        return issubclass(self.cls, PerInstantPlanner)

    @property
    def learns(self) -> bool:
        """Flown with `uavctl run --learn` (acts through a policy bundle)."""
        return issubclass(self.cls, PolicyPlanner)

    @property
    def transmits(self) -> bool:
        return bool(self.cls.transmits)


_REGISTRY: dict[str, PlannerEntry] = {}
_discovered = False


def register_planner(
    name: str,
    summary: str,
    *,
    argument: str | None = None,
    argument_required: bool = False,
    choices: Sequence[str] = (),
    factory: PlannerFactory | None = None,
) -> Callable[[PlannerT], PlannerT]:
    """Class decorator: make `cls` buildable as the spec `name` (or `name:ARG`)."""
    if not name or ":" in name or name != name.strip():
        raise ValueError(f"planner name {name!r}: non-empty, no ':' and no spaces")

    def decorate(cls: PlannerT) -> PlannerT:
        existing = _REGISTRY.get(name)
        if existing is not None and existing.cls is not cls:
            raise ValueError(
                f"planner {name!r} registered twice: {existing.cls.__module__}."
                f"{existing.cls.__qualname__} and {cls.__module__}.{cls.__qualname__}"
            )
        _REGISTRY[name] = PlannerEntry(
            name, summary, cls, argument, argument_required, tuple(choices), factory
        )
        return cls

    return decorate


def _discover() -> None:
    """Import every module of this package (they register on import), then entry points."""
    global _discovered
    if _discovered:
        return
    _discovered = True
    import uavctl.planners as package

    for info in pkgutil.iter_modules(package.__path__):
        if info.name not in _NOT_PLANNER_MODULES and not info.name.startswith("_"):
            importlib.import_module(f"{package.__name__}.{info.name}")
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        ep.load()


def registered() -> dict[str, PlannerEntry]:
    """name → entry, in registration order (simple baselines first)."""
    _discover()
    return dict(_REGISTRY)


def split_spec(spec: str) -> tuple[str, str | None]:
    name, sep, argument = spec.partition(":")
    return name, (argument if sep else None)


def int_argument(text: str, low: int = 1, high: int | None = None) -> int | None:
    """A planner argument read as an integer in [low, high], or None if it is not one.

    ASCII digits only: str.isdigit() also accepts '²' or '٣', which int() then refuses or
    reads; and the length is checked first, since int() refuses more than 4300 digits."""
    if not (text.isascii() and text.isdigit()):
        return None
    digits = text.lstrip("0") or "0"
    if len(digits) > (len(str(high)) if high is not None else 4000):
        return None
    value = int(digits)
    return value if low <= value and (high is None or value <= high) else None


def lookup(spec: str) -> PlannerEntry:
    """The entry of `spec`, its argument checked; PlannerSpecError naming spec and the choices."""
    name, argument = split_spec(spec)
    entries = registered()
    entry = entries.get(name)
    if entry is None:
        known = ", ".join(e.usage for e in entries.values())
        raise PlannerSpecError(f"unknown planner {spec!r}; known: {known}")
    if argument is None and entry.argument_required:
        raise PlannerSpecError(f"planner {spec!r} needs an argument: {entry.usage}")
    if argument is not None and entry.argument is None:
        raise PlannerSpecError(f"planner {name!r} takes no argument, got {spec!r}")
    if argument is not None and entry.choices and argument not in entry.choices:
        raise PlannerSpecError(
            f"planner {spec!r}: {entry.argument} must be one of {', '.join(entry.choices)}"
        )
    if argument is not None and not argument:
        raise PlannerSpecError(f"planner {spec!r}: empty {entry.argument}")
    return entry


def make_planner(spec: str, context: PlanningContext, scenario: Scenario | None = None) -> Planner:
    """Build a planner from its spec (`kmeans`, `exhaustive:torch`, `dqn:policies/paper-dqn`)."""
    entry = lookup(spec)
    _, argument = split_spec(spec)
    if entry.factory is not None:
        return entry.factory(context, scenario, argument)
    from_spec: Any = getattr(entry.cls, "from_spec", None)
    if from_spec is not None:
        return from_spec(context, scenario, argument)
    return entry.cls(context)  # type: ignore[call-arg]


def planner_label(spec: str) -> str:
    """Column name for a planner spec: `dqn:policies/paper-dqn` → `dqn:paper-dqn`."""
    name, argument = split_spec(spec)
    if argument is not None and ("/" in argument or "\\" in argument):
        return f"{name}:" + argument.replace("\\", "/").rstrip("/").split("/")[-1]
    return spec


def planner_help(width: int = 22) -> str:
    """One line per registered planner, `usage  summary`, for `--help` texts."""
    lines = []
    for entry in registered().values():
        lines.append(f"  {entry.usage:<{width}} {entry.summary}")
        if entry.choices:
            lines.append(f"  {'':<{width}} {entry.argument}: {', '.join(entry.choices)}")
    return "\n".join(lines)


def planner_choices() -> str:
    """`fixed, kmeans, …, dqn:PATH`: the usages, comma-separated (for an option's short help)."""
    return ", ".join(e.usage for e in registered().values())


def add_planner_list(parser: argparse.ArgumentParser) -> None:
    """Append the list of every registered planner to a subcommand's `--help` (as its epilog)."""
    base: Any = parser.formatter_class
    if not issubclass(base, argparse.RawDescriptionHelpFormatter):
        # the command's own formatter (e.g. defaults shown), with the epilog printed as written
        formatter: Any = type(
            "PlannerListFormatter", (argparse.RawDescriptionHelpFormatter, base), {}
        )
        parser.formatter_class = formatter
    listing = "planners (--planner SPEC):\n" + planner_help()
    parser.epilog = f"{parser.epilog}\n\n{listing}" if parser.epilog else listing
