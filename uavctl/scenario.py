"""Scenario files (`scenarios/*.toml`): schema, loader and validation.

Every error names the file, the field and the value, e.g.
`scenarios/x.toml: uavs.count = -1: must be ≥ 1`. A scenario's content hash (SHA-256 over its
validated content in canonical JSON, comments and key order ignored) identifies it.

Frames: x = east, y = north, metres from the area's (0, 0) corner, whose geodetic position is
`origin`. Heights are metres above the origin's altitude.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.netmodel.channel import (
    A2G_ENVIRONMENTS,
    GROUND_PATH_LOSS_PRESETS,
    A2GEnvironment,
    GroundPathLoss,
)
from uavctl.netmodel.mobility import Leg, RandomWalkMobility, Rect, UEGroup
from uavctl.netmodel.network import Network, RadioConfig

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"


class ScenarioError(ValueError):
    """A scenario file is missing, malformed or fails validation."""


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
    content: dict[str, Any] = field(repr=False)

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
    canonical = json.dumps(content, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


class _Reader:
    """Typed access into the TOML tree that remembers field paths for error messages."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.seen: set[str] = set()

    def fail(self, field_path: str, value: Any, message: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {field_path} = {value!r}: {message}")

    def table(self, tree: dict[str, Any], key: str, path: str, required: bool = True) -> dict:
        full = f"{path}.{key}" if path else key
        if key not in tree:
            if required:
                raise ScenarioError(f"{self.source}: {full}: missing required table")
            return {}
        value = tree[key]
        if not isinstance(value, dict):
            raise self.fail(full, value, "must be a table")
        return value

    def get(
        self,
        tree: dict[str, Any],
        key: str,
        path: str,
        kind: type | tuple[type, ...],
        default: Any = ...,
    ) -> Any:
        full = f"{path}.{key}" if path else key
        if key not in tree:
            if default is ...:
                raise ScenarioError(f"{self.source}: {full}: missing required field")
            return default
        value = tree[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, bool) and bool not in kinds:
            raise self.fail(full, value, f"must be {_kind_name(kinds)}")
        if not isinstance(value, kinds):
            raise self.fail(full, value, f"must be {_kind_name(kinds)}")
        if isinstance(value, float) and not math.isfinite(value):
            raise self.fail(full, value, "must be finite")
        return value

    def positive(self, tree: dict, key: str, path: str, default: Any = ...) -> float:
        value = self.get(tree, key, path, float, default)
        if value <= 0:
            raise self.fail(f"{path}.{key}", value, "must be > 0")
        return value

    def count(self, tree: dict, key: str, path: str, minimum: int = 1, default: Any = ...) -> int:
        value = self.get(tree, key, path, int, default)
        if value < minimum:
            raise self.fail(f"{path}.{key}", value, f"must be ≥ {minimum}")
        return value

    @staticmethod
    def check_keys(tree: dict[str, Any], allowed: set[str], path: str, source: str) -> None:
        unknown = sorted(set(tree) - allowed)
        if unknown:
            where = f"{path}." if path else ""
            raise ScenarioError(
                f"{source}: {where}{unknown[0]}: unknown key"
                f" (allowed here: {', '.join(sorted(allowed))})"
            )


def _kind_name(kinds: tuple[type, ...]) -> str:
    names = {
        int: "an integer",
        float: "a number",
        str: "a string",
        bool: "true or false",
        list: "an array",
        dict: "a table",
    }
    return " or ".join(names.get(k, k.__name__) for k in kinds)


_TOP_KEYS = {
    "name",
    "description",
    "area",
    "origin",
    "time",
    "channel",
    "gbs",
    "uavs",
    "ues",
    "planning",
    "seeds",
}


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
    r = _Reader(source)
    _Reader.check_keys(tree, _TOP_KEYS, "", source)
    name = r.get(tree, "name", "", str)
    if not name.strip():
        raise r.fail("name", name, "must not be empty")
    description = r.get(tree, "description", "", str, "")

    area_t = r.table(tree, "area", "")
    _Reader.check_keys(area_t, {"width_m", "height_m"}, "area", source)
    width_m = r.positive(area_t, "width_m", "area")
    height_m = r.positive(area_t, "height_m", "area")
    area = Rect(0.0, 0.0, width_m, height_m)

    origin_t = r.table(tree, "origin", "")
    _Reader.check_keys(origin_t, {"latitude_deg", "longitude_deg", "altitude_m"}, "origin", source)
    lat = r.get(origin_t, "latitude_deg", "origin", float)
    lon = r.get(origin_t, "longitude_deg", "origin", float)
    if not -90.0 < lat < 90.0:
        raise r.fail("origin.latitude_deg", lat, "must be in (−90, 90)")
    if not -180.0 <= lon <= 180.0:
        raise r.fail("origin.longitude_deg", lon, "must be in [−180, 180]")
    origin = GeodeticOrigin(lat, lon, r.get(origin_t, "altitude_m", "origin", float, 0.0))

    time_t = r.table(tree, "time", "")
    _Reader.check_keys(time_t, {"instants", "instant_s"}, "time", source)
    instants = r.count(time_t, "instants", "time", minimum=2)
    instant_s = r.positive(time_t, "instant_s", "time")

    radio, fading = _parse_channel(r, r.table(tree, "channel", ""), source)

    gbs_list = tree.get("gbs", [])
    if not isinstance(gbs_list, list):
        raise r.fail("gbs", gbs_list, "must be an array of tables ([[gbs]])")
    gbs_xy = []
    gbs_tx: set[float] = set()
    for k, g in enumerate(gbs_list):
        gp = f"gbs[{k}]"
        if not isinstance(g, dict):
            raise r.fail(gp, g, "must be a table")
        _Reader.check_keys(g, {"x_m", "y_m", "tx_dbm"}, gp, source)
        x = r.get(g, "x_m", gp, float)
        y = r.get(g, "y_m", gp, float)
        _check_inside(r, f"{gp}.x_m/y_m", (x, y), area)
        gbs_xy.append((x, y))
        gbs_tx.add(r.get(g, "tx_dbm", gp, float, radio.gbs_tx_dbm))
    if len(gbs_tx) > 1:
        raise r.fail("gbs[*].tx_dbm", sorted(gbs_tx), "all GBSs must share one transmit power")
    if gbs_tx:
        radio = _replace(radio, gbs_tx_dbm=gbs_tx.pop())

    uav_t = r.table(tree, "uavs", "")
    _Reader.check_keys(
        uav_t,
        {"count", "altitude_m", "tx_dbm", "speed_m_s", "altitude_band_m", "launch_xy_m"},
        "uavs",
        source,
    )
    n_uavs = r.count(uav_t, "count", "uavs")
    altitude_m = r.positive(uav_t, "altitude_m", "uavs")
    radio = _replace(radio, uav_tx_dbm=r.get(uav_t, "tx_dbm", "uavs", float, radio.uav_tx_dbm))
    speed = r.positive(uav_t, "speed_m_s", "uavs")
    band = r.get(uav_t, "altitude_band_m", "uavs", list, [altitude_m * 0.5, altitude_m * 1.5])
    if (
        len(band) != 2
        or not all(isinstance(b, int | float) for b in band)
        or not 0 < band[0] < altitude_m < band[1]
    ):
        raise r.fail(
            "uavs.altitude_band_m", band, "must be [min, max] with 0 < min < uavs.altitude_m < max"
        )
    launch = r.get(uav_t, "launch_xy_m", "uavs", list)
    if len(launch) != n_uavs:
        raise r.fail("uavs.launch_xy_m", launch, f"must list {n_uavs} points (uavs.count)")
    launch_xy = []
    for k, pt in enumerate(launch):
        fp = f"uavs.launch_xy_m[{k}]"
        if not (
            isinstance(pt, list)
            and len(pt) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in pt)
        ):
            raise r.fail(fp, pt, "must be [x_m, y_m]")
        _check_inside(r, fp, (float(pt[0]), float(pt[1])), area)
        launch_xy.append((float(pt[0]), float(pt[1])))

    ue_t = r.table(tree, "ues", "")
    _Reader.check_keys(ue_t, {"count", "speed_m_s", "groups"}, "ues", source)
    n_ues = r.count(ue_t, "count", "ues")
    ue_speed = r.positive(ue_t, "speed_m_s", "ues")
    groups = _parse_groups(r, ue_t, n_ues, area, source)

    plan_t = r.table(tree, "planning", "", required=False)
    _Reader.check_keys(plan_t, {"grid_size"}, "planning", source)
    grid_size = r.count(plan_t, "grid_size", "planning", minimum=1, default=10)
    if grid_size * grid_size < n_uavs:
        raise r.fail(
            "planning.grid_size",
            grid_size,
            f"a {grid_size}×{grid_size} grid cannot place {n_uavs} UAVs (uavs.count)",
        )

    seeds_t = r.table(tree, "seeds", "")
    _Reader.check_keys(seeds_t, {"ue_init", "walk", "fading"}, "seeds", source)
    seeds = Seeds(*(r.count(seeds_t, k, "seeds", minimum=0) for k in ("ue_init", "walk", "fading")))

    return Scenario(
        name=name,
        description=description,
        path=path,
        area=area,
        origin=origin,
        instants=instants,
        instant_s=instant_s,
        radio=radio,
        fading=fading,
        gbs_xy_m=np.array(gbs_xy, dtype=np.float64).reshape(-1, 2),
        n_uavs=n_uavs,
        uav_altitude_m=altitude_m,
        uav_speed_m_s=speed,
        uav_altitude_band_m=(float(band[0]), float(band[1])),
        launch_xy_m=np.array(launch_xy, dtype=np.float64),
        ue_speed_m_s=ue_speed,
        ue_groups=groups,
        grid_size=grid_size,
        seeds=seeds,
        content=tree,
    )


def _replace(radio: RadioConfig, **changes: Any) -> RadioConfig:
    from dataclasses import replace

    return replace(radio, **changes)


def _check_inside(r: _Reader, field_path: str, xy: tuple[float, float], area: Rect) -> None:
    if not (area.x_min_m <= xy[0] <= area.x_max_m and area.y_min_m <= xy[1] <= area.y_max_m):
        raise r.fail(
            field_path,
            list(xy),
            f"outside the area [0, {area.x_max_m:g}] × [0, {area.y_max_m:g}] m",
        )


_CHANNEL_KEYS = {
    "a2g",
    "a2g_custom",
    "carrier_hz",
    "pl_max_db",
    "noise_dbm_per_hz",
    "bandwidth_hz",
    "spectrum",
    "fading",
    "ground",
    "ground_eta_db",
    "ground_alpha",
}


def _parse_channel(r: _Reader, t: dict[str, Any], source: str) -> tuple[RadioConfig, str]:
    _Reader.check_keys(t, _CHANNEL_KEYS, "channel", source)
    a2g_name = r.get(t, "a2g", "channel", str, "paper")
    if a2g_name == "custom":
        c = r.table(t, "a2g_custom", "channel")
        _Reader.check_keys(c, {"a", "b", "eta_los_db", "eta_nlos_db"}, "channel.a2g_custom", source)
        a2g = A2GEnvironment(
            *(
                r.get(c, k, "channel.a2g_custom", float)
                for k in ("a", "b", "eta_los_db", "eta_nlos_db")
            )
        )
    elif a2g_name in A2G_ENVIRONMENTS:
        a2g = A2G_ENVIRONMENTS[a2g_name]
    else:
        raise r.fail(
            "channel.a2g",
            a2g_name,
            f"unknown A2G environment (known: {', '.join(A2G_ENVIRONMENTS)}, custom)",
        )
    ground_name = r.get(t, "ground", "channel", str, "paper")
    if ground_name not in GROUND_PATH_LOSS_PRESETS:
        raise r.fail(
            "channel.ground",
            ground_name,
            f"unknown ground path-loss preset (known: {', '.join(GROUND_PATH_LOSS_PRESETS)})",
        )
    preset = GROUND_PATH_LOSS_PRESETS[ground_name]
    ground = GroundPathLoss(
        eta_db=r.get(t, "ground_eta_db", "channel", float, preset.eta_db),
        alpha=r.positive(t, "ground_alpha", "channel", preset.alpha),
    )
    spectrum = r.get(t, "spectrum", "channel", str, "shared")
    if spectrum not in ("shared", "split"):
        raise r.fail("channel.spectrum", spectrum, "must be 'shared' or 'split'")
    fading = r.get(t, "fading", "channel", str, "rayleigh")
    if fading not in ("rayleigh", "none"):
        raise r.fail("channel.fading", fading, "must be 'rayleigh' or 'none'")
    radio = RadioConfig(
        a2g=a2g,
        ground=ground,
        carrier_hz=r.positive(t, "carrier_hz", "channel", 2e9),
        pl_max_db=r.get(t, "pl_max_db", "channel", float, 103.0),
        noise_dbm_per_hz=r.get(t, "noise_dbm_per_hz", "channel", float, -174.0),
        bandwidth_hz=r.positive(t, "bandwidth_hz", "channel", 1e6),
        spectrum=spectrum,  # type: ignore[arg-type]
    )
    return radio, fading


def _parse_rect(r: _Reader, value: Any, field_path: str, area: Rect) -> Rect:
    if not (
        isinstance(value, list)
        and len(value) == 4
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise r.fail(field_path, value, "must be [x_min_m, y_min_m, x_max_m, y_max_m]")
    rect = Rect(*(float(v) for v in value))
    if rect.x_min_m >= rect.x_max_m or rect.y_min_m >= rect.y_max_m:
        raise r.fail(field_path, value, "must have x_min < x_max and y_min < y_max")
    if (
        rect.x_min_m < area.x_min_m
        or rect.y_min_m < area.y_min_m
        or rect.x_max_m > area.x_max_m
        or rect.y_max_m > area.y_max_m
    ):
        raise r.fail(
            field_path, value, f"outside the area [0, {area.x_max_m:g}] × [0, {area.y_max_m:g}] m"
        )
    return rect


def _parse_groups(
    r: _Reader, ue_t: dict, n_ues: int, area: Rect, source: str
) -> tuple[UEGroup, ...]:
    raw = ue_t.get("groups")
    if raw is None:
        return (UEGroup("all", n_ues, area, (Leg(1.0, "free"),)),)
    if not isinstance(raw, list) or not raw:
        raise r.fail("ues.groups", raw, "must be a non-empty array of tables ([[ues.groups]])")
    shares: list[float] = []
    parsed: list[tuple[str, Rect, tuple[Leg, ...], float]] = []
    for k, g in enumerate(raw):
        gp = f"ues.groups[{k}]"
        if not isinstance(g, dict):
            raise r.fail(gp, g, "must be a table")
        _Reader.check_keys(g, {"name", "share", "start", "legs", "drift_probability"}, gp, source)
        gname = r.get(g, "name", gp, str)
        share = r.get(g, "share", gp, float)
        if not 0.0 < share <= 1.0:
            raise r.fail(f"{gp}.share", share, "must be in (0, 1]")
        start = g.get("start", "area")
        start_rect = area if start == "area" else _parse_rect(r, start, f"{gp}.start", area)
        drift = r.get(g, "drift_probability", gp, float, 0.9)
        if not 0.0 <= drift <= 1.0:
            raise r.fail(f"{gp}.drift_probability", drift, "must be in [0, 1]")
        legs_raw = g.get("legs", [{"until": 1.0, "target": "free"}])
        if not isinstance(legs_raw, list) or not legs_raw:
            raise r.fail(f"{gp}.legs", legs_raw, "must be a non-empty array of tables")
        legs: list[Leg] = []
        previous = 0.0
        for j, leg in enumerate(legs_raw):
            lp = f"{gp}.legs[{j}]"
            if not isinstance(leg, dict):
                raise r.fail(lp, leg, "must be a table")
            _Reader.check_keys(leg, {"until", "target"}, lp, source)
            until = r.get(leg, "until", lp, float)
            if not previous < until <= 1.0:
                raise r.fail(
                    f"{lp}.until",
                    until,
                    f"must increase along the legs and lie in ({previous:g}, 1]",
                )
            previous = until
            target = leg.get("target", "free")
            if target in ("free", "home"):
                legs.append(Leg(until, target))
            elif isinstance(target, list):
                legs.append(Leg(until, _parse_rect(r, target, f"{lp}.target", area)))
            else:
                raise r.fail(
                    f"{lp}.target",
                    target,
                    "must be 'free', 'home' or [x_min_m, y_min_m, x_max_m, y_max_m]",
                )
        shares.append(share)
        parsed.append((gname, start_rect, tuple(legs), drift))
    if abs(sum(shares) - 1.0) > 1e-9:
        raise r.fail("ues.groups[*].share", shares, "shares must add up to 1")
    counts = [round(s * n_ues) for s in shares]
    counts[-1] = n_ues - sum(counts[:-1])  # rounding remainder goes to the last group
    if min(counts) < 0:
        raise r.fail("ues.groups[*].share", shares, f"cannot split {n_ues} UEs this way")
    return tuple(
        UEGroup(gname, c, start_rect, legs, drift)
        for (gname, start_rect, legs, drift), c in zip(parsed, counts, strict=True)
    )
