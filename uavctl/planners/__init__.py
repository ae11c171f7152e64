"""Planners share one interface (`uavctl.planners.base`) and one registry (`.registry`).

Specs on the command line: `NAME` or `NAME:ARG`, e.g. `kmeans`, `exhaustive:torch`,
`dqn:policies/paper-dqn`; `planner_help()` lists every registered planner. How to add one:
docs/contributing.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uavctl.planners.base import (
    FloatArray,
    PerInstantPlanner,
    Planner,
    PlanningContext,
    PolicyPlanner,
    assign_min_travel,
)
from uavctl.planners.registry import (
    PlannerEntry,
    PlannerSpecError,
    lookup,
    make_planner,
    planner_choices,
    planner_help,
    planner_label,
    register_planner,
    registered,
)
from uavctl.planners.simple import FixedPlanner, KMeansPlanner, OffPlanner

if TYPE_CHECKING:
    from uavctl.scenario import Scenario


def planning_context(scenario: Scenario) -> PlanningContext:
    return PlanningContext(
        network=scenario.network(),
        area_width_m=scenario.width_m,
        area_height_m=scenario.height_m,
        n_uavs=scenario.n_uavs,
        step_m=scenario.uav_step_m,
        instants=scenario.instants,
        grid_size=scenario.grid_size,
    )


def initial_uav_positions(context: PlanningContext, ue_xy_m: FloatArray) -> FloatArray:
    """The paper's initial state: the positions optimal at t = 0 (exhaustive on the grid)."""
    from uavctl.planners.exhaustive import optimal_positions

    return optimal_positions(
        context.network, ue_xy_m, context.grid_candidates_xy_m(), context.n_uavs
    )


__all__ = [
    "FixedPlanner",
    "KMeansPlanner",
    "OffPlanner",
    "PerInstantPlanner",
    "Planner",
    "PlannerEntry",
    "PlannerSpecError",
    "PlanningContext",
    "PolicyPlanner",
    "assign_min_travel",
    "initial_uav_positions",
    "lookup",
    "make_planner",
    "planner_choices",
    "planner_help",
    "planner_label",
    "planning_context",
    "register_planner",
    "registered",
]
