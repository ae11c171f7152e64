"""`dqn:PATH` planner: a policy bundle moves every UAV one step per instant.

Runtime only (`uavctl.policy`, numpy): observation from the UE snapshot and the current (reported)
UAV positions, greedy action per UAV, one step of the bundle's step length, clipped to the area.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from uavctl.planners.base import FloatArray, Planner, PlanningContext
from uavctl.policy import BundleError, PolicyBundle, encode_observation, load_bundle

if TYPE_CHECKING:
    from uavctl.scenario import Scenario


class DQNPlanner(Planner):
    name = "dqn"

    def __init__(self, context: PlanningContext, bundle: PolicyBundle) -> None:
        super().__init__(context)
        bundle.check_compatible(context.n_uavs)
        self.bundle = bundle
        self.spec = bundle.observation
        self.moves_m = bundle.moves * bundle.step_m  # (5, 2) displacement per action
        self.last_actions: np.ndarray | None = None

    @classmethod
    def from_bundle(
        cls, path: str | Path, context: PlanningContext, scenario: Scenario | None = None
    ) -> DQNPlanner:
        bundle = load_bundle(path, n_uavs=context.n_uavs)
        if scenario is not None:
            _check_scenario(bundle, scenario)
        return cls(context, bundle)

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        obs = encode_observation(self.spec, uav, ue_xy_m, instant)
        self.last_actions = self.bundle.act(obs)
        return self.context.clamp_to_area(uav + self.moves_m[self.last_actions])


def _check_scenario(bundle: PolicyBundle, scenario: Scenario) -> None:
    """The observation is normalised by the scenario: refuse sizes it was not trained for."""
    spec = bundle.observation
    where = f"{bundle.path}/policy.json" if bundle.path else "policy bundle"
    if (spec.width_m, spec.height_m) != (scenario.width_m, scenario.height_m):
        raise BundleError(
            f"{where}: field observation.width_m/height_m = {spec.width_m:g}/{spec.height_m:g}, "
            f"but scenario {scenario.name!r} is {scenario.width_m:g}/{scenario.height_m:g} m"
        )
    if abs(bundle.step_m - scenario.uav_step_m) > 1e-9:
        raise BundleError(
            f"{where}: field step_m = {bundle.step_m:g}, but scenario {scenario.name!r} moves a "
            f"UAV {scenario.uav_step_m:g} m per instant"
        )
