"""`dqn:PATH` planner: a policy bundle moves every UAV one step per instant.

Runtime only (`uavctl.policy`, numpy): observation from the UE snapshot and the current (reported)
UAV positions, greedy action per UAV, one step of the bundle's step length, clipped to the area.
A fleet-agnostic bundle (deep set, `ego-set`) flies any fleet inside its trained ranges: its
encoder is bound to this scenario's area, fleet and ground stations, and the whole fleet is one
batched forward pass.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from uavctl.planners.base import ActionArray, FloatArray, Planner, PlanningContext, PolicyPlanner
from uavctl.planners.registry import register_planner
from uavctl.policy import BundleError, PolicyBundle, load_bundle
from uavctl.policy.observer import BundleObserver
from uavctl.policy.route_prior import RouteFollower

if TYPE_CHECKING:
    from uavctl.scenario import Scenario


@register_planner(
    "dqn",
    "a policy bundle moves each UAV one step per instant (shipped: `uavctl policies`)",
    argument="NAME|DIR",
    argument_required=True,
)
class DQNPlanner(PolicyPlanner):
    name = "dqn"

    def __init__(self, context: PlanningContext, bundle: PolicyBundle) -> None:
        super().__init__(context)
        area = (context.area_width_m, context.area_height_m)
        bundle.check_compatible(context.n_uavs, area_m=area)
        self.bundle = bundle
        self._spec = bundle.observation_for(_ContextScenario(context))
        self._moves_m = bundle.moves * bundle.step_m  # (5, 2) displacement per action
        self._last_actions: ActionArray | None = None
        # the forecast, the motion history, the gains and the filter's budget: what it sees
        self._observer = BundleObserver(bundle, self._spec)

    @classmethod
    def from_spec(
        cls, context: PlanningContext, scenario: Scenario | None, argument: str | None
    ) -> DQNPlanner:
        assert argument is not None  # the registry requires PATH
        return cls.from_bundle(argument, context, scenario)

    @classmethod
    def from_bundle(
        cls, path: str | Path, context: PlanningContext, scenario: Scenario | None = None
    ) -> DQNPlanner:
        n_ues = scenario.n_ues if scenario is not None else None
        area = (context.area_width_m, context.area_height_m)
        bundle = load_bundle(path, n_uavs=context.n_uavs, n_ues=n_ues, area_m=area)
        if scenario is not None:
            _check_scenario(bundle, scenario)
        return cls(context, bundle)

    def reset(self, initial_uav_xy_m: FloatArray) -> None:
        self._observer.reset()  # a new horizon: no motion or forecast history

    @property
    def route_follower(self) -> RouteFollower | None:
        """The bundle's route prior in this run (`uavctl.policy.route_prior`), if it has one."""
        return self._observer.route

    @property
    def extra_metrics(self) -> dict[str, float]:
        """What a route prior did in the last horizon: UAV-instants flown on the route's move,
        and the instant the crowd left the schedule (−1: never)."""
        route = self._observer.route
        if route is None:
            return {}
        off = route.off_schedule_at
        return {
            "route_moves": float(route.routed_moves),
            "route_off_schedule_at_instant": float(-1 if off is None else off),
        }

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        obs = self.observation(uav, ue_xy_m, instant)
        return self.apply_actions(uav, self.choose(self.bundle.q_values(obs), obs))

    def choose(self, q_values: NDArray[np.float32], obs: NDArray[np.float32]) -> ActionArray:
        """The actions on Q-values of the last `observation`, within the bundle's filter."""
        return self._observer.choose(q_values, obs)

    # --- what the controller and the in-loop learner use (PolicyPlanner) ---
    def chosen_actions(self) -> ActionArray | None:
        return self._last_actions

    def policy_bundle(self) -> PolicyBundle:
        return self.bundle

    def observation(
        self, uav_xy_m: FloatArray, ue_xy_m: FloatArray, instant: int
    ) -> NDArray[np.float32]:
        return self._observer.observe(uav_xy_m, ue_xy_m, instant)

    def apply_actions(self, uav_xy_m: FloatArray, actions: ActionArray) -> FloatArray:
        self._last_actions = np.asarray(actions, dtype=np.int64)
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        return self.context.clamp_to_area(uav + self._moves_m[self._last_actions])

    def set_weights(self, weights: list[tuple[NDArray[np.float32], NDArray[np.float32]]]) -> None:
        self.bundle.weights = weights


class _ContextScenario:
    """What `ObservationSpec.bind` reads of a scenario, from a planning context."""

    def __init__(self, context: PlanningContext) -> None:
        self.n_uavs = context.n_uavs
        self.width_m = context.area_width_m
        self.height_m = context.area_height_m
        self.instants = context.instants
        self.gbs_xy_m = np.asarray(context.network.gbs_xy_m, dtype=np.float64).reshape(-1, 2)
        self.network = context.network
        self.uav_step_m = context.step_m


def _check_scenario(bundle: PolicyBundle, scenario: Scenario) -> None:
    """The observation is normalised by the scenario: refuse sizes it was not trained for (a
    fleet-agnostic bundle's ranges are checked by `load_bundle`; its step length is fixed)."""
    spec = bundle.observation
    where = f"{bundle.path}/policy.json" if bundle.path else "policy bundle"
    if not bundle.fleet_agnostic and (spec.width_m, spec.height_m) != (
        scenario.width_m,
        scenario.height_m,
    ):
        raise BundleError(
            f"{where}: field observation.width_m/height_m = {spec.width_m:g}/{spec.height_m:g}, "
            f"but scenario {scenario.name!r} is {scenario.width_m:g}/{scenario.height_m:g} m"
        )
    if abs(bundle.step_m - scenario.uav_step_m) > 1e-9:
        raise BundleError(
            f"{where}: field step_m = {bundle.step_m:g}, but scenario {scenario.name!r} moves a "
            f"UAV {scenario.uav_step_m:g} m per instant"
        )


@register_planner(
    "dqn-ensemble",
    "several policy bundles of one encoding: each UAV takes the move of the highest mean Q",
    argument="A,B[,...]",
    argument_required=True,
)
class DQNEnsemblePlanner(Planner):
    """Bundles trained alike (e.g. seeds of one recipe) act as one: one observation (the first
    member's encoder, which they must all share), the members' Q-values averaged, one argmax per
    UAV. Seeds fail on different crowds, and their mean is steadier than any one of them
    (docs/dqn.md). Not a `PolicyPlanner`: `run --learn` fine-tunes one bundle, not this."""

    name = "dqn-ensemble"

    def __init__(self, context: PlanningContext, members: list[DQNPlanner]) -> None:
        super().__init__(context)
        if len(members) < 2:
            raise BundleError(f"dqn-ensemble: give at least two bundles, got {len(members)}")
        lead = members[0]
        for other in members[1:]:
            where = f"dqn-ensemble: {other.bundle.path}"
            if other._spec != lead._spec:
                raise BundleError(
                    f"{where}: field observation = {other.bundle.observation.to_json()} is not "
                    f"{lead.bundle.path}'s {lead.bundle.observation.to_json()}"
                )
            if not np.array_equal(other._moves_m, lead._moves_m):
                raise BundleError(f"{where}: its actions/step_m differ from {lead.bundle.path}'s")
            if other.bundle.ue_forecast != lead.bundle.ue_forecast:
                seen = [m.bundle.ue_forecast for m in (other, lead)]
                raise BundleError(
                    f"{where}: field ue_forecast = {seen[0].to_json() if seen[0] else None} is "
                    f"not {lead.bundle.path}'s {seen[1].to_json() if seen[1] else None}"
                )
            if other.bundle.action_filter != lead.bundle.action_filter:
                show = [m.bundle.action_filter for m in (other, lead)]
                raise BundleError(
                    f"{where}: field action_filter = "
                    f"{show[0].to_json() if show[0] else None} is not {lead.bundle.path}'s "
                    f"{show[1].to_json() if show[1] else None}"
                )
        self.members = members

    @classmethod
    def from_spec(
        cls, context: PlanningContext, scenario: Scenario | None, argument: str | None
    ) -> DQNEnsemblePlanner:
        assert argument is not None  # the registry requires the list
        paths = [p.strip() for p in argument.split(",") if p.strip()]
        return cls(context, [DQNPlanner.from_bundle(p, context, scenario) for p in paths])

    def reset(self, initial_uav_xy_m: FloatArray) -> None:
        for member in self.members:
            member.reset(initial_uav_xy_m)

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        lead = self.members[0]
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        obs = lead.observation(uav, ue_xy_m, instant)
        q = np.mean([m.bundle.q_values(obs) for m in self.members], axis=0)
        # the members' shared filter (if any), on the gains the lead's observer scored
        return lead.apply_actions(uav, lead.choose(q, obs))

    def chosen_actions(self) -> ActionArray | None:
        return self.members[0].chosen_actions()
