"""Registration of the reference planners (one place, so the registry needs one hook).

- `route-oracle` (`route-oracle:P`: at most P coordinate passes, default 4): the hindsight route
  optimiser; it knows the evaluated walk (`uavctl.planners.route_oracle`).
- `exhaustive-lattice`: the grid exhaustive refined on the step lattice every instant
  (`uavctl.planners.lattice.LatticeRefinedPlanner`).
- `planned-route[:WALKS]`: one route planned by the oracle on training walks (default 101),
  flown blind (`uavctl.planners.planned_route`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uavctl.planners.base import Planner, PlanningContext

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

REFERENCE_PLANNER_NAMES = ("route-oracle", "exhaustive-lattice", "planned-route:WALKS")


def make_reference_planner(
    spec: str, context: PlanningContext, scenario: Scenario | None = None
) -> Planner | None:
    """The reference planner `spec` names, or None if it names none of them."""
    name, _, arg = spec.partition(":")
    if name == "route-oracle":
        from uavctl.planners.route_oracle import RouteOraclePlanner

        if arg and not (arg.isdigit() and int(arg) >= 1):
            raise ValueError(f"{spec}: passes must be an integer ≥ 1, e.g. route-oracle:2")
        return RouteOraclePlanner(context, max_passes=int(arg) if arg else 4)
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

        if scenario is None:
            raise ValueError(f"{spec}: needs the scenario (it plans on the scenario's walks)")
        walks = parse_walks(arg) if arg else DEFAULT_TRAINING_WALKS
        return PlannedRoutePlanner(context, scenario, walks)
    return None
