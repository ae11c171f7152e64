"""`planned-route:WALKS`: a causal baseline, one route planned on training walks and flown blind.

The route oracle (`uavctl.planners.route_oracle`) solves one route for the training walks (by
default walk 101; `planned-route:101,102,103` or `planned-route:101-105` plans one route for
the mean over several); the planner then flies it unchanged, ignoring the UEs it is shown. It
never sees the evaluated walk: the only walks it generates are the training walks, through
`walk_source` (the scenario's walk generator unless a caller substitutes one, as the causality
test does). A learned movement policy is worth flying only if it beats this, above all on crowd
motions it did not see.

Keep the training walks disjoint from the evaluated ones (`uavctl.train.evaluate` refuses an
overlap). Routes are cached by content in `cache_dir` (planning T = 500 takes minutes).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from uavctl.planners.base import FloatArray, Planner, PlanningContext
from uavctl.planners.registry import register_planner
from uavctl.planners.route_oracle import (
    DEFAULT_ANCHOR_EVERY,
    DEFAULT_CACHE_DIR,
    DEFAULT_PASSES,
    RouteSolution,
    oracle_for,
    solve_cached,
)

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

DEFAULT_TRAINING_WALKS = (101,)
WalkSource = Callable[[int, int], FloatArray]  # (instants, walk seed) → (T, U, 2)


def parse_walks(text: str) -> tuple[int, ...]:
    """`101` / `101,102` / `101-105` → walk seeds (ValueError naming the text otherwise)."""
    walks: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                walks.extend(range(lo, hi + 1))
            else:
                walks.append(int(part))
    except ValueError:
        raise ValueError(
            f"planned-route:{text}: walks must be seeds like 101, 101,102 or 101-105"
        ) from None
    if not walks or min(walks) < 0:
        raise ValueError(f"planned-route:{text}: need at least one walk seed ≥ 0")
    return tuple(dict.fromkeys(walks))


def _from_spec(
    context: PlanningContext, scenario: Scenario | None, argument: str | None
) -> Planner:
    from uavctl.planners.references import make_reference_planner

    spec = "planned-route" + ("" if argument is None else f":{argument}")
    return make_reference_planner(spec, context, scenario)  # type: ignore[return-value]


@register_planner(
    "planned-route",
    "causal baseline: one route planned by the oracle on training walks (default 101), flown blind",
    argument="WALKS[@SCENARIO][:P[,K]]",
    factory=_from_spec,
)
class PlannedRoutePlanner(Planner):
    """Flies the route the oracle planned on `training_walks` (never the evaluated walk)."""

    name = "planned-route"

    def __init__(
        self,
        context: PlanningContext,
        scenario: Scenario,
        training_walks: tuple[int, ...] = DEFAULT_TRAINING_WALKS,
        walk_source: WalkSource | None = None,
        cache_dir: str | Path | None = DEFAULT_CACHE_DIR,
        max_passes: int = DEFAULT_PASSES,
        anchor_every: int = DEFAULT_ANCHOR_EVERY,
    ) -> None:
        super().__init__(context)
        self.training_walks = tuple(int(w) for w in training_walks)
        self.instants = int(context.instants)
        self.walk_source: WalkSource = walk_source or (
            lambda instants, seed: scenario.ue_trajectory(instants, seed)
        )
        self.oracle = oracle_for(context, max_passes, anchor_every)
        self.cache_dir = cache_dir
        self._planned: dict[bytes, RouteSolution] = {}
        self._route: FloatArray | None = None
        self.solution: RouteSolution | None = None
        self.extra_metrics: dict[str, float] = {}

    def plan_route(self, initial_uav_xy_m: FloatArray) -> RouteSolution:
        """The route from these start positions over the scenario's T (planned once, cached)."""
        initial = np.array(initial_uav_xy_m, dtype=np.float64)[:, :2]
        key = initial.tobytes()
        if key not in self._planned:
            walks = [self.walk_source(self.instants, w) for w in self.training_walks]
            self._planned[key] = solve_cached(self.oracle, walks, initial, self.cache_dir)
        return self._planned[key]

    def reset(self, initial_uav_xy_m: FloatArray) -> None:
        self.solution = self.plan_route(initial_uav_xy_m)
        self._route = self.solution.route_xy_m
        self.extra_metrics = {
            "planned_on_walks_objective_mean_channel_bps": self.solution.objective_bps,
            "plan_solve_s": self.solution.solve_s,
        }

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        if self._route is None:  # no reset: plan from where the UAVs are at the first call
            self.reset(uav_xy_m)
        assert self._route is not None
        # blind: the UE snapshot is not read; past the planned horizon the UAVs hold position
        return self._route[min(instant, len(self._route) - 1)].copy()
