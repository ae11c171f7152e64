"""Registration of the reference planners (one place, so the registry needs one hook).

- `route-oracle` (`route-oracle:P`: at most P coordinate passes, default 2): the hindsight route
  optimiser; it knows the evaluated walk (`uavctl.planners.route_oracle`).
- `exhaustive-lattice`: the grid exhaustive refined on the step lattice every instant
  (`uavctl.planners.lattice.LatticeRefinedPlanner`).
- `planned-route[:WALKS][@SCENARIO][:P]`: one route planned by the oracle (P passes) on
  training walks (default 101) of the evaluated scenario, or of SCENARIO (a file or
  `variant:INDEX`: e.g. the paper's schedule flown on a variant), from the evaluated start,
  flown blind (`uavctl.planners.planned_route`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uavctl.planners.base import Planner, PlanningContext

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

REFERENCE_PLANNER_NAMES = (
    "route-oracle[:P]",
    "exhaustive-lattice",
    "planned-route:WALKS[@SCENARIO][:P]",
)


def make_reference_planner(
    spec: str, context: PlanningContext, scenario: Scenario | None = None
) -> Planner | None:
    """The reference planner `spec` names, or None if it names none of them."""
    name, _, arg = spec.partition(":")
    if name == "route-oracle":
        from uavctl.planners.route_oracle import DEFAULT_PASSES, RouteOraclePlanner

        if arg and not (arg.isdigit() and int(arg) >= 1):
            raise ValueError(f"{spec}: passes must be an integer ≥ 1, e.g. route-oracle:2")
        return RouteOraclePlanner(context, max_passes=int(arg) if arg else DEFAULT_PASSES)
    if name == "exhaustive-lattice":
        if arg:
            raise ValueError(f"{spec}: exhaustive-lattice takes no argument")
        from uavctl.planners.lattice import LatticeRefinedPlanner

        return LatticeRefinedPlanner(context)
    if name == "planned-route":
        from uavctl.planners.planned_route import (
            DEFAULT_TRAINING_WALKS,
            PlannedRoutePlanner,
            parse_walks,
        )
        from uavctl.planners.route_oracle import DEFAULT_PASSES

        passes = DEFAULT_PASSES
        head, sep, tail = arg.rpartition(":")
        if sep and not head.endswith("@variant"):  # a trailing :P: the oracle's passes
            if not (tail.isdigit() and int(tail) >= 1):
                raise ValueError(f"{spec}: passes must be an integer ≥ 1, e.g. planned-route:101:2")
            arg, passes = head, int(tail)
        walks_text, _, source = arg.partition("@")
        if source:  # plan on another scenario's walks (e.g. the paper's, flown on a variant)
            from uavctl.variants import load_variant

            plan_on = load_variant(source)
            if (plan_on.width_m, plan_on.height_m, plan_on.n_uavs, plan_on.uav_step_m) != (
                context.area_width_m, context.area_height_m, context.n_uavs, context.step_m,
            ):  # fmt: skip
                raise ValueError(f"{spec}: {source} has another area, fleet or step")
        elif scenario is None:
            raise ValueError(f"{spec}: needs the scenario (it plans on the scenario's walks)")
        else:
            plan_on = scenario
        walks = parse_walks(walks_text) if walks_text else DEFAULT_TRAINING_WALKS
        return PlannedRoutePlanner(context, plan_on, walks, max_passes=passes)
    return None
