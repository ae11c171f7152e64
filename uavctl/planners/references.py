"""Registration of the reference planners (one place, so the registry needs one hook).

- `route-oracle` (`route-oracle:P[,K]`: at most P coordinate passes, default 2, and an
  anchored start every K instants, default 100, 0 for none): the hindsight route optimiser; it
  knows the evaluated walk (`uavctl.planners.route_oracle`).
- `exhaustive-lattice`: the grid exhaustive refined on the step lattice every instant
  (`uavctl.planners.lattice.LatticeRefinedPlanner`).
- `planned-route[:WALKS][@SCENARIO][:P[,K]]`: one route planned by the oracle (P passes, K as
  above) on training walks (default 101) of the evaluated scenario, or of SCENARIO (a file or
  `variant:INDEX`: e.g. the paper's schedule flown on a variant), from the evaluated start,
  flown blind (`uavctl.planners.planned_route`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uavctl.planners.base import Planner, PlanningContext

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

REFERENCE_PLANNER_NAMES = (
    "route-oracle[:P[,K]]",
    "exhaustive-lattice",
    "planned-route:WALKS[@SCENARIO][:P[,K]]",
)


def make_reference_planner(
    spec: str, context: PlanningContext, scenario: Scenario | None = None
) -> Planner | None:
    """The reference planner `spec` names, or None if it names none of them."""
    name, _, arg = spec.partition(":")
    if name == "route-oracle":
        from uavctl.planners.route_oracle import RouteOraclePlanner, parse_oracle_settings

        passes, every = parse_oracle_settings(arg, spec)
        return RouteOraclePlanner(context, max_passes=passes, anchor_every=every)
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
        from uavctl.planners.route_oracle import parse_oracle_settings

        head, sep, tail = arg.rpartition(":")
        settings = ""
        if sep and not head.endswith("@variant"):  # a trailing :P[,K]: the oracle's settings
            settings, arg = tail, head
        passes, every = parse_oracle_settings(settings, spec)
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
        return PlannedRoutePlanner(context, plan_on, walks, max_passes=passes, anchor_every=every)
    return None
