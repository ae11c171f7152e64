"""Planners share one interface (`Planner.plan`: UE snapshot + UAV positions in, positions out).

Specs on the command line: `fixed`, `kmeans`, `exhaustive`, `off`, `dqn:PATH` (a policy bundle).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uavctl.planners.base import FloatArray, Planner, PlanningContext
from uavctl.planners.simple import FixedPlanner, KMeansPlanner, OffPlanner

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

PLANNER_NAMES = (
    "fixed", "kmeans", "exhaustive", "off", "dqn:PATH",
    "route-oracle", "exhaustive-lattice", "planned-route:WALKS",
)  # fmt: skip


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


def planner_label(spec: str) -> str:
    """Column name for a planner spec: `dqn:policies/paper-dqn` → `dqn:paper-dqn`."""
    if spec.startswith("dqn:"):
        return "dqn:" + spec[4:].rstrip("/").split("/")[-1]
    return spec


def make_planner(spec: str, context: PlanningContext, scenario: Scenario | None = None) -> Planner:
    """Build a planner from its command-line spec."""
    if spec == "fixed":
        return FixedPlanner(context)
    if spec == "kmeans":
        return KMeansPlanner(context)
    if spec == "off":
        return OffPlanner(context)
    if spec == "exhaustive":
        from uavctl.planners.exhaustive import ExhaustivePlanner

        return ExhaustivePlanner(context)
    if spec.startswith("dqn:"):
        from uavctl.planners.dqn import DQNPlanner

        return DQNPlanner.from_bundle(spec[4:], context, scenario)
    from uavctl.planners.references import make_reference_planner

    reference = make_reference_planner(spec, context, scenario)
    if reference is not None:
        return reference
    raise ValueError(f"unknown planner {spec!r}; known: {', '.join(PLANNER_NAMES)}")


__all__ = [
    "PLANNER_NAMES",
    "FixedPlanner",
    "KMeansPlanner",
    "OffPlanner",
    "Planner",
    "PlanningContext",
    "initial_uav_positions",
    "make_planner",
    "planner_label",
    "planning_context",
]
