"""Scenario files (`scenarios/*.toml`): one typed schema drives parsing, validation and errors.

The file format is written once, as the dataclasses below (`ScenarioFile` and its tables):
each field's type says what the TOML value must be (a number, an integer, one of some words, a
table, an array of tables), its `field(default=…, metadata=rule(…))` the default, the checks
and, for a structured value ([x, y], a rectangle), its reader. `parse_scenario_file` walks that
definition; nothing else knows the field names, the defaults or the allowed keys. The few rules
that relate fields (a point inside the area, a count that matches a list) are checked after it,
in `_cross_checks`.

Every error names the file, the field and the value, e.g.
`scenarios/x.toml: uavs.count = -1: must be ≥ 1`.

A scenario's content hash is SHA-256 over the *validated, normalised* content in canonical JSON:
every default spelled out, numbers as the type the schema gives them, so `1000` and `1000.0`, or
an omitted field and its default written out, give the same hash; comments and key order do not
count.

Frames: x = east, y = north, metres from the area's (0, 0) corner, whose geodetic position is
`origin`. Heights are metres above the origin's altitude.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import types
import typing
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, is_dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from uavctl.netmodel.channel import (
    A2G_ENVIRONMENTS,
    GROUND_PATH_LOSS_PRESETS,
    A2GEnvironment,
    GroundPathLoss,
)
from uavctl.netmodel.mobility import Leg, RandomWalkMobility, Rect, Target, UEGroup
from uavctl.netmodel.network import Network, RadioConfig

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"
_RADIO = RadioConfig()  # the radio defaults the schema's defaults come from


class ScenarioError(ValueError):
    """A scenario file is missing, malformed or fails validation."""


# --- the schema ---------------------------------------------------------------------------------

# A check gets the value and the fields read before it in the same table; it returns an error
# message, or None when the value is fine.
Check = Callable[[Any, dict[str, Any]], str | None]
# A reader turns a raw TOML value into the field's value, or returns an error message (a str).
Reader = Callable[[Any], Any]


class _Invalid(str):
    """A reader's error message (so that a reader can return a plain string value as well)."""


def rule(
    *,
    checks: tuple[Check, ...] = (),
    read: Reader | None = None,
    default_from: Callable[[dict[str, Any]], Any] | None = None,
    non_empty: bool = False,
    toml: str = "",
    doc: str = "",
) -> dict[str, Any]:
    """A schema field's rules, as `dataclasses.field` metadata.

    `checks` and `read` as above; `default_from(earlier)`: the default, computed from the fields
    read before it in the table (such a field still declares a placeholder default of its type);
    `non_empty`: an array that must not be empty; `toml`: the TOML spelling named in errors
    (`[[gbs]]`); `doc`: what the field means, with units.
    """
    return {
        "checks": checks,
        "read": read,
        "default_from": default_from,
        "non_empty": non_empty,
        "toml": toml,
        "doc": doc,
    }


def positive(value: float, _: dict[str, Any]) -> str | None:
    return None if value > 0 else "must be > 0"


def at_least(minimum: int) -> Check:
    def check(value: int, _: dict[str, Any]) -> str | None:
        return None if value >= minimum else f"must be ≥ {minimum}"

    return check


def at_most(maximum: int, why: str) -> Check:
    def check(value: int, _: dict[str, Any]) -> str | None:
        return None if value <= maximum else f"must be ≤ {maximum} ({why})"

    return check


def plausible(lo: float, hi: float, unit: str) -> Check:
    """A physical quantity in a plausible range: a finite but absurd value (1e308 dBm/Hz) gives
    results that look normal (0 Mbit/s) instead of an error."""

    def check(value: float, _: dict[str, Any]) -> str | None:
        ok = lo <= value <= hi
        return None if ok else f"must be in [{lo:g}, {hi:g}] {unit} (a plausible range)"

    return check


# Plausible ranges of the radio's dB/dBm fields; every shipped scenario and preset lies inside.
# Noise density: thermal noise at 290 K is −174 dBm/Hz; the range leaves room for any noise figure.
NOISE_DBM_PER_HZ = plausible(-220.0, -100.0, "dBm/Hz")
# Transmit power: from 1 µW (−30 dBm) to 1 kW (+60 dBm); shipped: 37 dBm (UAV), 40 dBm (GBS).
TX_DBM = plausible(-30.0, 60.0, "dBm")
# Path losses, thresholds and excess losses: a loss is ≥ 0 dB; 300 dB is far past any link.
LOSS_DB = plausible(0.0, 300.0, "dB")
# Carrier: 10 MHz to 300 GHz (the path-loss models are fitted in the low GHz; shipped: 2 GHz).
CARRIER_HZ = plausible(1e7, 3e11, "Hz")
# Bandwidth per UE channel: 1 kHz to 10 GHz (shipped: 1 MHz).
BANDWIDTH_HZ = plausible(1e3, 1e10, "Hz")
# The G×G candidate grid is scored against every UE before the first instant (G² × UEs link
# tables, even for `--planner off`) and searched by exhaustive planners every instant: 100 is
# 10 000 candidates, 4× the finest shipped grid (24, scenarios/huge.toml); 100 000 needed 74 GiB.
MAX_GRID_SIZE = 100
# ... and those tables take ~66 bytes a (candidate, UE) link (measured: a 60×60 grid over
# huge.toml's 20 000 UEs, 7.2e7 links, peaked at 4.8 GB for `--planner fixed`): 5e7 links is
# ~3.3 GB, 4× the largest shipped scenario's (huge.toml: 576 × 20 000 = 1.15e7)
MAX_CANDIDATE_UE_LINKS = 50_000_000


def within(lo: float, hi: float, lo_open: bool, hi_open: bool, shown: str) -> Check:
    def check(value: float, _: dict[str, Any]) -> str | None:
        ok_lo = value > lo if lo_open else value >= lo
        ok_hi = value < hi if hi_open else value <= hi
        return None if ok_lo and ok_hi else f"must be in {shown}"

    return check


def one_of(choices: Callable[[], list[str]], what: str) -> Check:
    def check(value: str, _: dict[str, Any]) -> str | None:
        known = choices()
        return None if value in known else f"{what} (known: {', '.join(known)})"

    return check


def not_blank(value: str, _: dict[str, Any]) -> str | None:
    return None if value.strip() else "must not be empty"


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def read_point(value: Any) -> Any:
    """[x_m, y_m] → (x, y) floats."""
    if isinstance(value, list) and len(value) == 2 and all(_is_number(v) for v in value):
        return [float(v) for v in value]
    return _Invalid("must be [x_m, y_m]")


def read_rect(value: Any) -> Any:
    """[x_min_m, y_min_m, x_max_m, y_max_m] with min < max."""
    if not (isinstance(value, list) and len(value) == 4 and all(_is_number(v) for v in value)):
        return _Invalid("must be [x_min_m, y_min_m, x_max_m, y_max_m]")
    rect = [float(v) for v in value]
    if rect[0] >= rect[2] or rect[1] >= rect[3]:
        return _Invalid("must have x_min < x_max and y_min < y_max")
    return rect


def read_start(value: Any) -> Any:
    return value if value == "area" else read_rect(value)


def read_target(value: Any) -> Any:
    if value in ("free", "home"):
        return value
    if isinstance(value, list):
        return read_rect(value)
    return _Invalid("must be 'free', 'home' or [x_min_m, y_min_m, x_max_m, y_max_m]")


def read_points(value: Any) -> Any:
    if not isinstance(value, list):
        return _Invalid("must be an array")
    return value  # each point is read by `_cross_checks`, which names its index


def read_band(value: Any) -> Any:
    if isinstance(value, list) and len(value) == 2 and all(_is_number(v) for v in value):
        return [float(v) for v in value]
    return _Invalid("must be [min, max] with 0 < min < uavs.altitude_m < max")


def band_inside(value: list[float], earlier: dict[str, Any]) -> str | None:
    ok = 0 < value[0] < earlier["altitude_m"] < value[1]
    return None if ok else "must be [min, max] with 0 < min < uavs.altitude_m < max"


@dataclass(frozen=True, kw_only=True)
class AreaSpec:
    width_m: float = field(metadata=rule(checks=(positive,), doc="extent east, m"))
    height_m: float = field(metadata=rule(checks=(positive,), doc="extent north, m"))


@dataclass(frozen=True, kw_only=True)
class OriginSpec:
    """Geodetic position of the area's (0, 0) corner."""

    latitude_deg: float = field(
        metadata=rule(checks=(within(-90.0, 90.0, True, True, "(−90, 90)"),))
    )
    longitude_deg: float = field(
        metadata=rule(checks=(within(-180.0, 180.0, False, False, "[−180, 180]"),))
    )
    altitude_m: float = field(default=0.0)


@dataclass(frozen=True, kw_only=True)
class TimeSpec:
    instants: int = field(metadata=rule(checks=(at_least(2),), doc="T, decisions per episode"))
    instant_s: float = field(metadata=rule(checks=(positive,), doc="seconds per instant"))


@dataclass(frozen=True, kw_only=True)
class A2GCustomSpec:
    a: float
    b: float
    eta_los_db: float = field(metadata=rule(checks=(LOSS_DB,), doc="LoS excess loss, dB"))
    eta_nlos_db: float = field(metadata=rule(checks=(LOSS_DB,), doc="NLoS excess loss, dB"))


def _ground_default(attr: str) -> Callable[[dict[str, Any]], float]:
    return lambda earlier: getattr(GROUND_PATH_LOSS_PRESETS[earlier["ground"]], attr)


@dataclass(frozen=True, kw_only=True)
class ChannelSpec:
    a2g: str = field(
        default="paper",
        metadata=rule(
            checks=(one_of(lambda: [*A2G_ENVIRONMENTS, "custom"], "unknown A2G environment"),)
        ),
    )
    a2g_custom: A2GCustomSpec | None = field(
        default=None, metadata=rule(doc="read when a2g = 'custom'")
    )
    carrier_hz: float = field(
        default=_RADIO.carrier_hz, metadata=rule(checks=(positive, CARRIER_HZ), doc="Hz")
    )
    pl_max_db: float = field(
        default=_RADIO.pl_max_db,
        metadata=rule(checks=(LOSS_DB,), doc="a UAV serves a UE only below this path loss, dB"),
    )
    noise_dbm_per_hz: float = field(
        default=_RADIO.noise_dbm_per_hz,
        metadata=rule(checks=(NOISE_DBM_PER_HZ,), doc="noise density, dBm/Hz"),
    )
    bandwidth_hz: float = field(
        default=_RADIO.bandwidth_hz, metadata=rule(checks=(positive, BANDWIDTH_HZ), doc="Hz")
    )
    spectrum: Literal["shared", "split"] = field(default="shared")
    fading: Literal["rayleigh", "none"] = field(default="rayleigh")
    ground: str = field(
        default="paper",
        metadata=rule(
            checks=(
                one_of(lambda: list(GROUND_PATH_LOSS_PRESETS), "unknown ground path-loss preset"),
            )
        ),
    )
    ground_eta_db: float = field(
        default=math.nan,
        metadata=rule(default_from=_ground_default("eta_db"), checks=(LOSS_DB,), doc="dB at 1 m"),
    )
    ground_alpha: float = field(
        default=math.nan, metadata=rule(default_from=_ground_default("alpha"), checks=(positive,))
    )


@dataclass(frozen=True, kw_only=True)
class GbsSpec:
    x_m: float
    y_m: float
    tx_dbm: float = field(default=_RADIO.gbs_tx_dbm, metadata=rule(checks=(TX_DBM,), doc="dBm"))


@dataclass(frozen=True, kw_only=True)
class UavSpec:
    count: int = field(metadata=rule(checks=(at_least(1),)))
    altitude_m: float = field(metadata=rule(checks=(positive,), doc="the common altitude H"))
    tx_dbm: float = field(default=_RADIO.uav_tx_dbm, metadata=rule(checks=(TX_DBM,), doc="dBm"))
    speed_m_s: float = field(metadata=rule(checks=(positive,)))
    altitude_band_m: list[float] = field(
        default_factory=list,
        metadata=rule(
            default_from=lambda earlier: [earlier["altitude_m"] * 0.5, earlier["altitude_m"] * 1.5],
            read=read_band,
            checks=(band_inside,),
            doc="geofence band for the flight side",
        ),
    )
    launch_xy_m: list[list[float]] = field(
        metadata=rule(read=read_points, doc="take-off points, one per UAV")
    )


@dataclass(frozen=True, kw_only=True)
class LegSpec:
    until: float = field(metadata=rule(doc="fraction of the schedule this leg ends at"))
    target: str | list[float] = field(default="free", metadata=rule(read=read_target))


@dataclass(frozen=True, kw_only=True)
class UeGroupSpec:
    name: str
    share: float = field(metadata=rule(checks=(within(0.0, 1.0, True, False, "(0, 1]"),)))
    start: str | list[float] = field(default="area", metadata=rule(read=read_start))
    legs: tuple[LegSpec, ...] = field(
        default_factory=lambda: (LegSpec(until=1.0, target="free"),),
        metadata=rule(non_empty=True, doc="the schedule, in order"),
    )
    drift_probability: float = field(
        default=0.9, metadata=rule(checks=(within(0.0, 1.0, False, False, "[0, 1]"),))
    )


@dataclass(frozen=True, kw_only=True)
class UeSpec:
    count: int = field(metadata=rule(checks=(at_least(1),)))
    speed_m_s: float = field(metadata=rule(checks=(positive,)))
    groups: tuple[UeGroupSpec, ...] = field(
        default_factory=lambda: (UeGroupSpec(name="all", share=1.0),),
        metadata=rule(non_empty=True, toml="[[ues.groups]]", doc="default: one free-walking group"),
    )


@dataclass(frozen=True, kw_only=True)
class PlanningSpec:
    grid_size: int = field(
        default=10,
        metadata=rule(
            checks=(
                at_least(1),
                at_most(
                    MAX_GRID_SIZE,
                    f"at most {MAX_GRID_SIZE**2} candidates: the grid is scored against "
                    "every UE before the first instant, whatever the planner, in memory that "
                    "grows as grid_size²",
                ),
            ),
            doc="candidate grid is grid_size²",
        ),
    )


@dataclass(frozen=True, kw_only=True)
class SeedsSpec:
    ue_init: int = field(
        metadata=rule(checks=(at_least(0),), doc="initial UE positions and goal points")
    )
    walk: int = field(metadata=rule(checks=(at_least(0),), doc="UE walk noise of the evaluation"))
    fading: int = field(
        metadata=rule(checks=(at_least(0),), doc="small-scale fading per (instant, UE, BS)")
    )


@dataclass(frozen=True, kw_only=True)
class ScenarioFile:
    """The content of a scenario file, validated and normalised (every default filled in)."""

    name: str = field(metadata=rule(checks=(not_blank,)))
    description: str = field(default="")
    area: AreaSpec
    origin: OriginSpec
    time: TimeSpec
    channel: ChannelSpec
    gbs: tuple[GbsSpec, ...] = field(
        default_factory=tuple, metadata=rule(toml="[[gbs]]", doc="ground base stations")
    )
    uavs: UavSpec
    ues: UeSpec
    planning: PlanningSpec = field(default_factory=PlanningSpec)
    seeds: SeedsSpec

    def content(self) -> dict[str, Any]:
        """Plain JSON-able form (what the hash is of)."""
        return _plain(dataclasses.asdict(self))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):  # an absent optional table (None) is left out
        return {k: _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


# --- the walk over the schema -----------------------------------------------------------------


class _Walker:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field_path: str, value: Any, message: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {field_path} = {value!r}: {message}")

    def table(self, cls: type, tree: dict[str, Any], path: str) -> Any:
        hints = typing.get_type_hints(cls)
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(tree) - set(names))
        if unknown:
            where = f"{path}." if path else ""
            raise ScenarioError(
                f"{self.source}: {where}{unknown[0]}: unknown key"
                f" (allowed here: {', '.join(sorted(names))})"
            )
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            full = f"{path}.{f.name}" if path else f.name
            meta = f.metadata
            kind = hints[f.name]
            if f.name in tree:
                values[f.name] = self.value(kind, tree[f.name], full, meta)
            elif meta.get("default_from") is not None:
                values[f.name] = meta["default_from"](values)
            elif f.default is not MISSING or f.default_factory is not MISSING:
                default = f.default if f.default_factory is MISSING else f.default_factory()
                # a default written as a plain value is read like a spelled-out one; typed
                # defaults (a table, an array of tables, an absent optional table) are as is
                typed = default is None or isinstance(default, tuple) or is_dataclass(default)
                values[f.name] = default if typed else self.value(kind, default, full, meta)
            else:
                what = "table" if _table_class(kind) else "field"
                raise ScenarioError(f"{self.source}: {full}: missing required {what}")
            for check in meta.get("checks", ()):
                message = check(values[f.name], values)
                if message is not None:
                    raise self.fail(full, tree.get(f.name, values[f.name]), message)
        return cls(**values)

    def value(self, kind: Any, raw: Any, full: str, meta: Any) -> Any:
        if meta.get("read") is not None:
            out = meta["read"](raw)
            if isinstance(out, _Invalid):
                raise self.fail(full, raw, str(out))
            return out
        table_cls = _table_class(kind)
        if table_cls is not None:
            if not isinstance(raw, dict):
                raise self.fail(full, raw, "must be a table")
            return self.table(table_cls, raw, full)
        array_cls = _array_class(kind)
        if array_cls is not None:
            non_empty, hint = meta.get("non_empty", False), meta.get("toml", "")
            if not isinstance(raw, list) or (non_empty and not raw):
                what = "a non-empty array of tables" if non_empty else "an array of tables"
                raise self.fail(full, raw, f"must be {what}" + (f" ({hint})" if hint else ""))
            items = []
            for k, item in enumerate(raw):
                if not isinstance(item, dict):
                    raise self.fail(f"{full}[{k}]", item, "must be a table")
                items.append(self.table(array_cls, item, f"{full}[{k}]"))
            return tuple(items)
        if typing.get_origin(kind) is Literal:
            choices = typing.get_args(kind)
            if raw not in choices:
                raise self.fail(full, raw, "must be " + " or ".join(repr(c) for c in choices))
            return raw
        if kind is float:
            if isinstance(raw, bool) or not isinstance(raw, int | float):
                raise self.fail(full, raw, "must be a number")
            if not math.isfinite(raw):
                raise self.fail(full, raw, "must be finite")
            return float(raw)
        if kind is int:
            if isinstance(raw, bool) or not isinstance(raw, int):
                raise self.fail(full, raw, "must be an integer")
            return raw
        if kind is str:
            if not isinstance(raw, str):
                raise self.fail(full, raw, "must be a string")
            return raw
        raise TypeError(f"scenario schema: no reader for {full} ({kind!r})")  # a schema bug


def _table_class(kind: Any) -> type | None:
    if dataclasses.is_dataclass(kind) and isinstance(kind, type):
        return kind
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        for arg in typing.get_args(kind):
            if dataclasses.is_dataclass(arg):
                return typing.cast(type, arg)
    return None


def _array_class(kind: Any) -> type | None:
    if typing.get_origin(kind) is tuple:
        args = typing.get_args(kind)
        if len(args) == 2 and args[1] is Ellipsis and dataclasses.is_dataclass(args[0]):
            return typing.cast(type, args[0])
    return None


# --- rules that relate fields ---------------------------------------------------------------


def _check_inside(w: _Walker, field_path: str, xy: list[float], area: AreaSpec) -> None:
    if not (0.0 <= xy[0] <= area.width_m and 0.0 <= xy[1] <= area.height_m):
        raise w.fail(
            field_path,
            list(xy),
            f"outside the area [0, {area.width_m:g}] × [0, {area.height_m:g}] m",
        )


def _check_rect_inside(w: _Walker, field_path: str, rect: list[float], area: AreaSpec) -> None:
    if rect[0] < 0.0 or rect[1] < 0.0 or rect[2] > area.width_m or rect[3] > area.height_m:
        raise w.fail(
            field_path, rect, f"outside the area [0, {area.width_m:g}] × [0, {area.height_m:g}] m"
        )


def _cross_checks(w: _Walker, f: ScenarioFile) -> ScenarioFile:
    """The rules between fields; returns `f` with the launch points normalised."""
    if f.channel.a2g == "custom" and f.channel.a2g_custom is None:
        raise ScenarioError(f"{w.source}: channel.a2g_custom: missing required table")
    if f.channel.a2g != "custom" and f.channel.a2g_custom is not None:
        # not read: keep it out of the content so that it does not change the hash
        f = dataclasses.replace(f, channel=dataclasses.replace(f.channel, a2g_custom=None))
    for k, g in enumerate(f.gbs):
        _check_inside(w, f"gbs[{k}].x_m/y_m", [g.x_m, g.y_m], f.area)
    tx = sorted({g.tx_dbm for g in f.gbs})
    if len(tx) > 1:
        raise w.fail("gbs[*].tx_dbm", tx, "all GBSs must share one transmit power")
    launch = f.uavs.launch_xy_m
    if len(launch) != f.uavs.count:
        raise w.fail("uavs.launch_xy_m", launch, f"must list {f.uavs.count} points (uavs.count)")
    points = []
    for k, pt in enumerate(launch):
        xy = read_point(pt)
        if isinstance(xy, _Invalid):
            raise w.fail(f"uavs.launch_xy_m[{k}]", pt, str(xy))
        _check_inside(w, f"uavs.launch_xy_m[{k}]", xy, f.area)
        points.append(xy)
    f = dataclasses.replace(f, uavs=dataclasses.replace(f.uavs, launch_xy_m=points))
    for k, group in enumerate(f.ues.groups):
        if group.start != "area":
            _check_rect_inside(w, f"ues.groups[{k}].start", group.start, f.area)  # type: ignore[arg-type]
        previous = 0.0
        for j, leg in enumerate(group.legs):
            lp = f"ues.groups[{k}].legs[{j}]"
            if not previous < leg.until <= 1.0:
                raise w.fail(
                    f"{lp}.until",
                    leg.until,
                    f"must increase along the legs and lie in ({previous:g}, 1]",
                )
            previous = leg.until
            if isinstance(leg.target, list):
                _check_rect_inside(w, f"{lp}.target", leg.target, f.area)
    shares = [g.share for g in f.ues.groups]
    if abs(sum(shares) - 1.0) > 1e-9:
        raise w.fail("ues.groups[*].share", shares, "shares must add up to 1")
    counts = _group_counts(shares, f.ues.count)
    if min(counts) < 0:
        raise w.fail("ues.groups[*].share", shares, f"cannot split {f.ues.count} UEs this way")
    grid = f.planning.grid_size
    if grid * grid < f.uavs.count:
        raise w.fail(
            "planning.grid_size",
            grid,
            f"a {grid}×{grid} grid cannot place {f.uavs.count} UAVs (uavs.count)",
        )
    links = grid * grid * f.ues.count
    if links > MAX_CANDIDATE_UE_LINKS:
        raise w.fail(
            "planning.grid_size",
            grid,
            f"{grid * grid} candidates × {f.ues.count} UEs (ues.count) = {links:.3g} "
            f"candidate-UE links, above {MAX_CANDIDATE_UE_LINKS:.3g} (~66 bytes each, scored "
            "before the first instant): lower planning.grid_size or ues.count",
        )
    return f


def _group_counts(shares: list[float], n_ues: int) -> list[int]:
    counts = [round(s * n_ues) for s in shares]
    counts[-1] = n_ues - sum(counts[:-1])  # rounding remainder goes to the last group
    return counts


def describe_schema(cls: type = ScenarioFile, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(field path, type, default, description) of every field, from the schema itself."""
    rows: list[tuple[str, str, str, str]] = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        path = f"{prefix}{f.name}"
        kind = hints[f.name]
        sub = _table_class(kind) or _array_class(kind)
        if f.metadata.get("default_from") is not None:
            default = "derived"
        elif f.default is not MISSING:
            default = repr(f.default)
        elif f.default_factory is not MISSING:
            default = "see below" if sub else repr(f.default_factory())
        else:
            default = "required"
        type_name = (
            kind.__name__
            if isinstance(kind, type)
            else str(kind).replace("typing.", "").replace(f"{__name__}.", "")
        )
        rows.append((path, type_name, default, f.metadata.get("doc", "")))
        if sub is not None:
            rows += describe_schema(sub, f"{path}[*]." if _array_class(kind) else f"{path}.")
    return rows


def parse_scenario_file(tree: dict[str, Any], source: str = "<scenario>") -> ScenarioFile:
    """Validate a TOML tree against the schema → the normalised `ScenarioFile`."""
    w = _Walker(source)
    return _cross_checks(w, w.table(ScenarioFile, tree, ""))


# --- the scenario the rest of the package uses ----------------------------------------------------


@dataclass(frozen=True)
class GeodeticOrigin:
    latitude_deg: float
    longitude_deg: float
    altitude_m: float


@dataclass(frozen=True)
class Seeds:
    ue_init: int  # initial UE positions and goal points
    walk: int  # UE walk noise (evaluation); training draws per-episode seeds from it
    fading: int  # small-scale fading per (instant, UE, BS)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Build with `load_scenario`."""

    name: str
    description: str
    path: Path | None
    area: Rect
    origin: GeodeticOrigin
    instants: int
    instant_s: float
    radio: RadioConfig
    fading: str
    gbs_xy_m: np.ndarray
    n_uavs: int
    uav_altitude_m: float
    uav_speed_m_s: float
    uav_altitude_band_m: tuple[float, float]
    launch_xy_m: np.ndarray
    ue_speed_m_s: float
    ue_groups: tuple[UEGroup, ...]
    grid_size: int
    seeds: Seeds
    content: dict[str, Any] = field(repr=False)  # the normalised file content (`ScenarioFile`)

    @property
    def width_m(self) -> float:
        return self.area.x_max_m - self.area.x_min_m

    @property
    def height_m(self) -> float:
        return self.area.y_max_m - self.area.y_min_m

    @property
    def n_ues(self) -> int:
        return sum(g.count for g in self.ue_groups)

    @property
    def uav_step_m(self) -> float:
        """Distance a UAV covers in one instant (one action)."""
        return self.uav_speed_m_s * self.instant_s

    @property
    def ue_step_m(self) -> float:
        return self.ue_speed_m_s * self.instant_s

    @property
    def content_hash(self) -> str:
        return scenario_hash(self.content)

    def network(self) -> Network:
        return Network(self.radio, self.gbs_xy_m, self.uav_altitude_m)

    def mobility(self, instants: int | None = None) -> RandomWalkMobility:
        """UE mobility over the first `instants` (default T) of the scenario's schedule."""
        return RandomWalkMobility(
            self.area, self.ue_groups, self.ue_step_m, instants or self.instants, self.instants
        )

    def ue_trajectory(
        self, instants: int | None = None, walk_seed: int | None = None
    ) -> np.ndarray:
        """(T, U, 2) UE positions for the evaluation walk (or another walk seed)."""
        seed = self.seeds.walk if walk_seed is None else walk_seed
        rng = np.random.default_rng([seed, 0x3A1C])
        return self.mobility(instants).trajectory(self.seeds.ue_init, rng)


def scenario_hash(content: dict[str, Any]) -> str:
    """SHA-256 of canonical JSON (sorted keys, no spaces) of normalised content."""
    canonical = json.dumps(content, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises `ScenarioError` naming file, field and value."""
    from uavctl.resources import ResourceError, resolve_scenario

    try:
        p = resolve_scenario(path)  # a path as given, or a shipped scenario by name (`paper`)
    except ResourceError as exc:
        raise ScenarioError(str(exc)) from None
    source = str(path) if Path(path).exists() else str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{source}: no such scenario file") from None
    except UnicodeDecodeError as exc:  # a ValueError, not an OSError: a binary or Latin-1 file
        raise ScenarioError(
            f"{source}: not a UTF-8 text file (byte 0x{exc.object[exc.start]:02x} at offset "
            f"{exc.start}); TOML files are UTF-8"
        ) from None
    except OSError as exc:
        raise ScenarioError(f"{source}: cannot read: {exc}") from None
    try:
        tree = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    return parse_scenario(tree, source=source, path=p)


def parse_scenario(
    tree: dict[str, Any], source: str = "<scenario>", path: Path | None = None
) -> Scenario:
    """Validate a TOML tree and build the `Scenario` from its normalised content."""
    return scenario_from_file(parse_scenario_file(tree, source), path)


def _rect(r: str | list[float], area: Rect) -> Rect:
    return area if r == "area" else Rect(*r)  # type: ignore[misc]


def scenario_from_file(f: ScenarioFile, path: Path | None = None) -> Scenario:
    area = Rect(0.0, 0.0, f.area.width_m, f.area.height_m)
    ch = f.channel
    if ch.a2g == "custom":
        c = ch.a2g_custom
        assert c is not None  # _cross_checks
        a2g = A2GEnvironment(c.a, c.b, c.eta_los_db, c.eta_nlos_db)
    else:
        a2g = A2G_ENVIRONMENTS[ch.a2g]
    radio = RadioConfig(
        a2g=a2g,
        ground=GroundPathLoss(eta_db=ch.ground_eta_db, alpha=ch.ground_alpha),
        carrier_hz=ch.carrier_hz,
        pl_max_db=ch.pl_max_db,
        uav_tx_dbm=f.uavs.tx_dbm,
        gbs_tx_dbm=f.gbs[0].tx_dbm if f.gbs else _RADIO.gbs_tx_dbm,
        noise_dbm_per_hz=ch.noise_dbm_per_hz,
        bandwidth_hz=ch.bandwidth_hz,
        spectrum=ch.spectrum,
    )
    counts = _group_counts([g.share for g in f.ues.groups], f.ues.count)
    groups = tuple(
        UEGroup(
            g.name,
            n,
            _rect(g.start, area),
            tuple(
                Leg(
                    leg.until,
                    typing.cast(Target, leg.target)
                    if isinstance(leg.target, str)
                    else Rect(*leg.target),
                )
                for leg in g.legs
            ),
            g.drift_probability,
        )
        for g, n in zip(f.ues.groups, counts, strict=True)
    )
    return Scenario(
        name=f.name,
        description=f.description,
        path=path,
        area=area,
        origin=GeodeticOrigin(f.origin.latitude_deg, f.origin.longitude_deg, f.origin.altitude_m),
        instants=f.time.instants,
        instant_s=f.time.instant_s,
        radio=radio,
        fading=ch.fading,
        gbs_xy_m=np.array([[g.x_m, g.y_m] for g in f.gbs], dtype=np.float64).reshape(-1, 2),
        n_uavs=f.uavs.count,
        uav_altitude_m=f.uavs.altitude_m,
        uav_speed_m_s=f.uavs.speed_m_s,
        uav_altitude_band_m=(f.uavs.altitude_band_m[0], f.uavs.altitude_band_m[1]),
        launch_xy_m=np.array(f.uavs.launch_xy_m, dtype=np.float64).reshape(-1, 2),
        ue_speed_m_s=f.ues.speed_m_s,
        ue_groups=groups,
        grid_size=f.planning.grid_size,
        seeds=Seeds(f.seeds.ue_init, f.seeds.walk, f.seeds.fading),
        content=f.content(),
    )
