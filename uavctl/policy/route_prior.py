"""A planned route as a feed-forward prior under a bundle's own choice (`route_prior`).

A bundle may carry a route that the route oracle planned on training walks of its scenario
(`uavctl bundle route-prior`, `uavctl.planners.planned_route`). It also carries the schedule of
the crowd that route was planned for: the share of UEs in each quarter of the area at every
instant, the mean over the training walks. The route file is `route_prior.safetensors`,
listed with its SHA-256 under `files`.

- While the crowd keeps to that schedule, each UAV may fly the route's move (`RouteFollower`).
  "Keeps to" means that at every instant so far the present UEs' quarter shares were within
  `max_schedule_distance` (total variation) of the schedule's. The route's move is one step
  toward where the route has the UAV at this instant. It is flown wherever its gain on the
  present UEs is within `max_loss_pct` points of the UAV's best move's gain (from the instants
  that `max_loss_pct_from` names on, within their margins instead). Everywhere else the
  bundle's own choice stands.
- The first instant the crowd leaves the schedule, the prior is off for the rest of the run.
  A crowd that goes elsewhere is then followed by the policy alone. Past the route's last
  instant the prior is off too.
- `off_route_max_loss_pct`, where set, narrows the bundle's own action filter from the instant
  the prior is off: its moves must then be within that many points of the best move's gain in
  place of the filter's `max_loss_pct` (`BundleObserver.choose`). The filter's margin was set
  for the schedule the route knows (the paper's crowd must cross a valley of small losses to
  reach its gathering); off that schedule a narrower one follows unseen crowds better
  (docs/dqn.md, "Off the route, a narrower margin").

Why a quarter-share schedule: the paper's crowd gathers in one quarter and walks back. On
500 UEs the quarter shares of two walks of the same schedule differ by at most ~0.1 in total
variation, even from other UE starts. A crowd that gathers elsewhere, or later, passes that
within ~50 instants (docs/dqn.md, "A planned route under the policy").
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavctl.netmodel.mobility import MOVES, STAY
from uavctl.policy.action_filter import pct_on_gain_scale

ROUTE_FILE = "route_prior.safetensors"
KINDS = ("planned-route",)
SCHEDULE_KIND = "quarter-shares"
_KEYS = {"kind", "file", "max_loss_pct", "max_schedule_distance", "schedule", "instants",
         "planned_on", "max_loss_pct_from", "off_route_max_loss_pct"}  # fmt: skip


class RoutePriorError(ValueError):
    """A `route_prior` field or its file is malformed (the message names which)."""


def _toward_table() -> NDArray[np.int64]:
    """[axis, positive] → the action that steps along that axis (x: 0, y: 1) that way."""
    table = np.zeros((2, 2), dtype=np.int64)
    for axis in (0, 1):
        for positive in (0, 1):
            step = np.zeros(2)
            step[axis] = 1.0 if positive else -1.0
            table[axis, positive] = int(np.flatnonzero((step == MOVES).all(axis=1))[0])
    return table


_TOWARD = _toward_table()


def quarter_shares(ue_xy_m: ArrayLike, area_m: tuple[float, float]) -> NDArray[np.float64]:
    """(U, 2) UEs → (4,) the share of them in each quarter of the area, in the order
    (west-south, west-north, east-south, east-north)."""
    ue = np.asarray(ue_xy_m, dtype=np.float64)
    east = ue[:, 0] >= 0.5 * area_m[0]  # the middle line belongs to the east and north halves
    north = ue[:, 1] >= 0.5 * area_m[1]
    n, n_east, n_north = len(ue), np.count_nonzero(east), np.count_nonzero(north)
    n_en = np.count_nonzero(east & north)
    counts = np.array([n - n_east - n_north + n_en, n_north - n_en, n_east - n_en, n_en])
    return counts / max(n, 1)


def crowd_schedule(
    walks: list[NDArray[np.float64]], area_m: tuple[float, float]
) -> NDArray[np.float64]:
    """(T, U, 2) walks → (T, 4): their mean quarter shares at every instant (`quarter_shares`)."""
    shares = [[quarter_shares(ue, area_m) for ue in walk] for walk in walks]
    return np.asarray(np.mean(shares, axis=0), dtype=np.float64)


def check_thresholds(max_loss_pct: Any, max_schedule_distance: Any) -> None:
    """RoutePriorError naming the field unless the margin is > 0 and the distance in (0, 1]."""
    for name, value, high in (
        ("max_loss_pct", max_loss_pct, math.inf),
        ("max_schedule_distance", max_schedule_distance, 1.0),
    ):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise RoutePriorError(f"field route_prior.{name} = {value!r}: must be a number")
        if not (0.0 < float(value) <= high) or not math.isfinite(float(value)):
            bound = "> 0" if high == math.inf else f"in (0, {high:g}]"
            raise RoutePriorError(f"field route_prior.{name} = {value!r}: must be {bound}")


def _positive_number(value: Any) -> bool:
    """A finite int or float > 0 (never a bool)."""
    return not isinstance(value, bool) and isinstance(value, int | float) and 0 < value < math.inf


def check_off_route_margin(value: Any) -> float | None:
    """`off_route_max_loss_pct` (None: absent) as a float; RoutePriorError naming the field
    unless it is a number > 0."""
    if value is None:
        return None
    if not _positive_number(value):
        raise RoutePriorError(
            f"field route_prior.off_route_max_loss_pct = {value!r}: must be a number > 0"
        )
    return float(value)


def check_margin_phases(phases: Any, instants: int | None = None) -> tuple[tuple[int, float], ...]:
    """`max_loss_pct_from` ([[instant, pct], …], instants rising, each pct > 0) as a tuple;
    RoutePriorError naming the field and entry otherwise."""
    if not isinstance(phases, list | tuple):
        raise RoutePriorError(
            f"field route_prior.max_loss_pct_from = {phases!r}: must be a list of [instant, pct]"
        )
    out: list[tuple[int, float]] = []
    for i, entry in enumerate(phases):
        shown = list(entry) if isinstance(entry, tuple) else entry  # as policy.json has it
        where = f"field route_prior.max_loss_pct_from[{i}] = {shown!r}"
        if not isinstance(entry, list | tuple) or len(entry) != 2:
            raise RoutePriorError(f"{where}: must be [instant, pct]")
        start, pct = entry
        if isinstance(start, bool) or not isinstance(start, int) or start < 0:
            raise RoutePriorError(f"{where}: the instant must be an integer >= 0")
        if instants is not None and start >= instants:
            raise RoutePriorError(f"{where}: the instant is past the route's {instants} instants")
        if out and start <= out[-1][0]:
            raise RoutePriorError(f"{where}: the instants must rise")
        if not _positive_number(pct):
            raise RoutePriorError(f"{where}: the pct must be a number > 0")
        out.append((int(start), float(pct)))
    return tuple(out)


def parse_margin_phases(texts: list[str]) -> tuple[tuple[int, float], ...]:
    """[`400:2`, …] (`--max-loss-pct-from`) → ((400, 2.0), …); ValueError naming the text."""
    phases = []
    for text in texts:
        start, sep, pct = text.partition(":")
        try:
            if not sep:
                raise ValueError
            phases.append((int(start), float(pct)))
        except ValueError:
            raise ValueError(
                f"--max-loss-pct-from {text!r}: expected INSTANT:PCT, e.g. 400:2"
            ) from None
    return tuple(phases)


@dataclass(frozen=True, eq=False)
class RoutePrior:
    """A route (T, M, 2) and its crowd schedule (T, 4), with the two thresholds that gate it."""

    route_xy_m: NDArray[np.float64]
    schedule_shares: NDArray[np.float64]
    max_loss_pct: float
    max_schedule_distance: float
    planned_on: dict[str, Any] = field(default_factory=dict)  # provenance: scenario, walks
    # ((instant, pct), …): from each instant on, this margin in place of `max_loss_pct`
    max_loss_pct_from: tuple[tuple[int, float], ...] = ()
    # the bundle's action filter margin (points) once the prior is off; None: the filter's own
    off_route_max_loss_pct: float | None = None
    kind = "planned-route"

    def __post_init__(self) -> None:
        route = np.asarray(self.route_xy_m, dtype=np.float64)
        shares = np.asarray(self.schedule_shares, dtype=np.float64)
        if route.ndim != 3 or route.shape[2] != 2 or route.shape[0] < 1 or route.shape[1] < 1:
            raise RoutePriorError(
                f"tensor route_xy_m has shape {route.shape}, expected (instants, UAVs, 2)"
            )
        if shares.shape != (route.shape[0], 4):
            raise RoutePriorError(
                f"tensor schedule_shares has shape {shares.shape}, expected "
                f"({route.shape[0]}, 4): one row of quarter shares per route instant"
            )
        if not (np.isfinite(route).all() and np.isfinite(shares).all()):
            raise RoutePriorError("tensors route_xy_m / schedule_shares hold non-finite values")
        check_thresholds(self.max_loss_pct, self.max_schedule_distance)
        phases = check_margin_phases(list(self.max_loss_pct_from), route.shape[0])
        object.__setattr__(self, "max_loss_pct_from", phases)
        off = check_off_route_margin(self.off_route_max_loss_pct)
        object.__setattr__(self, "off_route_max_loss_pct", off)
        object.__setattr__(self, "route_xy_m", route)
        object.__setattr__(self, "schedule_shares", shares)

    @property
    def instants(self) -> int:
        return int(self.route_xy_m.shape[0])

    @property
    def n_uavs(self) -> int:
        return int(self.route_xy_m.shape[1])

    @property
    def margin(self) -> float:
        """`max_loss_pct` on the move gains' scale (as `GainMargin.margin`): 1 point = 0.1."""
        return pct_on_gain_scale(self.max_loss_pct)

    def margins(self) -> NDArray[np.float32]:
        """(T,) the margin at each route instant on the move gains' scale: `max_loss_pct`,
        then each `max_loss_pct_from` entry's from its instant on."""
        out = np.full(self.instants, self.margin, dtype=np.float32)
        for start, pct in self.max_loss_pct_from:
            out[start:] = np.float32(pct_on_gain_scale(pct))
        return out

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "kind": self.kind,
            "file": ROUTE_FILE,
            "instants": self.instants,
            "max_loss_pct": self.max_loss_pct,
            "max_schedule_distance": self.max_schedule_distance,
            "schedule": SCHEDULE_KIND,
            "planned_on": self.planned_on,
        }
        if self.max_loss_pct_from:  # absent where one margin holds throughout
            out["max_loss_pct_from"] = [[t, pct] for t, pct in self.max_loss_pct_from]
        if self.off_route_max_loss_pct is not None:  # absent: the filter's own margin throughout
            out["off_route_max_loss_pct"] = self.off_route_max_loss_pct
        return out

    def file_bytes(self) -> bytes:
        from safetensors.numpy import save

        return save(
            {
                "route_xy_m": np.ascontiguousarray(self.route_xy_m),
                "schedule_shares": np.ascontiguousarray(self.schedule_shares),
            }
        )

    @classmethod
    def from_json(cls, data: Any, root: Path, files: Any) -> RoutePrior:
        """The prior a policy.json `route_prior` names, its file checked against `files`."""
        if not isinstance(data, dict):
            raise RoutePriorError(f"field route_prior = {data!r} must be an object")
        if data.get("kind") not in KINDS:
            raise RoutePriorError(
                f"field route_prior.kind = {data.get('kind')!r} is not known (known: {list(KINDS)})"
            )
        unknown = set(data) - _KEYS
        if unknown:
            raise RoutePriorError(f"field route_prior has unknown key(s) {sorted(unknown)}")
        if data.get("schedule") != SCHEDULE_KIND:
            raise RoutePriorError(
                f"field route_prior.schedule = {data.get('schedule')!r}: expected {SCHEDULE_KIND!r}"
            )
        name = data.get("file")
        if name != ROUTE_FILE:
            raise RoutePriorError(f"field route_prior.file = {name!r}: expected {ROUTE_FILE!r}")
        listed = (files or {}).get(name) if isinstance(files, dict) else None
        digest = listed.get("sha256") if isinstance(listed, dict) else None
        path = root / name
        if not isinstance(digest, str):
            raise RoutePriorError(f"field files.{name}.sha256: missing (the route file's hash)")
        if not path.is_file():
            raise RoutePriorError(f"{path}: missing (field route_prior.file names it)")
        content = path.read_bytes()
        if hashlib.sha256(content).hexdigest() != digest:
            raise RoutePriorError(f"{path}: corrupt (SHA-256 differs from field files.{name})")
        from safetensors.numpy import load

        try:
            tensors = load(content)
            route, shares = tensors["route_xy_m"], tensors["schedule_shares"]
        except KeyError as exc:
            raise RoutePriorError(f"{path}: missing tensor {exc.args[0]}") from None
        except Exception as exc:  # a malformed safetensors header
            raise RoutePriorError(f"{path}: unreadable: {exc}") from None
        prior = cls(
            route,
            shares,
            data.get("max_loss_pct"),  # type: ignore[arg-type]
            data.get("max_schedule_distance"),  # type: ignore[arg-type]
            dict(data.get("planned_on") or {}),
            check_margin_phases(data.get("max_loss_pct_from", [])),
            data.get("off_route_max_loss_pct"),  # checked by __post_init__
        )
        if data.get("instants") != prior.instants:
            raise RoutePriorError(
                f"field route_prior.instants = {data.get('instants')!r}, but {path} holds "
                f"{prior.instants}"
            )
        return prior

    def follower(self, area_m: tuple[float, float], step_m: float) -> RouteFollower:
        return RouteFollower(self, area_m, step_m)


class RouteFollower:
    """One run of a `RoutePrior`: `observe` each instant, then `choose` over the bundle's own
    actions; `reset()` starts a new run (on schedule again)."""

    def __init__(self, prior: RoutePrior, area_m: tuple[float, float], step_m: float) -> None:
        self.prior = prior
        self.area_m = (float(area_m[0]), float(area_m[1]))
        self.step_m = float(step_m)
        self._margins = prior.margins()  # (T,) on the gains' scale
        self.reset()

    def reset(self) -> None:
        self.off_schedule_at: int | None = None  # the instant the crowd left the schedule
        self.routed_moves = 0  # UAV-instants flown on the route's move this run
        self._actions: NDArray[np.int64] | None = None
        self._margin = np.float32(self.prior.margin)  # the margin at the last `observe`'s instant

    @property
    def on(self) -> bool:
        """Whether the last `observe` left the route's moves to `choose`."""
        return self._actions is not None

    @property
    def off(self) -> bool:
        """Whether the prior is off for the rest of this run (the crowd left the schedule, or
        the run went past the route's last instant)."""
        return self.off_schedule_at is not None

    def observe(self, uav_xy_m: ArrayLike, ue_xy_m: ArrayLike, instant: int) -> None:
        """Check the present UEs against the schedule; where still on it, the route's moves."""
        self._actions = None
        if self.off_schedule_at is not None:
            return
        t = int(instant)
        if not 0 <= t < self.prior.instants:
            self.off_schedule_at = t
            return
        shares = quarter_shares(ue_xy_m, self.area_m)
        distance = 0.5 * float(np.abs(shares - self.prior.schedule_shares[t]).sum())
        if distance > self.prior.max_schedule_distance:
            self.off_schedule_at = t
            return
        self._margin = self._margins[t]
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        if len(uav) != self.prior.n_uavs:
            raise RoutePriorError(
                f"field route_prior: the route is for {self.prior.n_uavs} UAVs, this fleet has "
                f"{len(uav)}"
            )
        to_go = self.prior.route_xy_m[t] - uav
        axis = (np.abs(to_go[:, 1]) > np.abs(to_go[:, 0])).astype(np.int64)
        along = to_go[np.arange(len(uav)), axis]
        toward = _TOWARD[axis, (along > 0).astype(np.int64)]
        self._actions = np.where(np.abs(along) >= self.step_m / 2.0, toward, STAY)

    def choose(self, actions: NDArray[np.int64], gains: NDArray[np.float32]) -> NDArray[np.int64]:
        """`actions` with the route's move in place wherever it is within the margin of the
        best of `gains` (M, 5), the move gains on the present UEs (the margin of the last
        `observe`'s instant)."""
        if self._actions is None:
            return actions
        gain = np.asarray(gains, dtype=np.float32)
        route_gain = gain[np.arange(len(gain)), self._actions]
        ok = route_gain >= gain.max(axis=1) - self._margin
        self.routed_moves += int(ok.sum())
        return np.where(ok, self._actions, actions).astype(np.int64)
