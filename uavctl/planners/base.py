"""The planner interface: a UE snapshot and the current UAV positions in, new UAV positions out.

Three shapes of planner, one entry point (`Planner.plan`):

- `Planner`: anything that maps (UEs, current UAVs, instant) → new UAV positions.
- `PerInstantPlanner`: *decide* the set of target positions from the UE snapshot and the instant
  alone (no history, so `uavctl eval --workers` splits the horizon over Ray workers), then
  *assign* them to the UAVs by minimal total travel (needs the previous positions; cheap).
- `PolicyPlanner`: acts through one discrete action per UAV from a policy bundle; exposes what
  the in-loop learner (`uavctl run --learn`) needs through named methods.

Every planner declares `transmits` (False: the UAVs are off, only the ground network serves).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray

from uavctl.netmodel.network import Network

if TYPE_CHECKING:
    from uavctl.policy import PolicyBundle

FloatArray = NDArray[np.float64]
ActionArray = NDArray[np.int64]


@dataclass(frozen=True)
class PlanningContext:
    """What every planner may know about the scenario (nothing that changes per instant)."""

    network: Network
    area_width_m: float
    area_height_m: float
    n_uavs: int
    step_m: float  # how far a UAV moves in one instant
    instants: int
    grid_size: int  # G: candidates are the centres of a G×G grid over the area

    def grid_candidates_xy_m(self, grid_size: int | None = None) -> FloatArray:
        """(G², 2) centres of a G×G grid over the area, row-major from (0, 0)."""
        g = self.grid_size if grid_size is None else grid_size
        xs = (np.arange(g) + 0.5) * (self.area_width_m / g)
        ys = (np.arange(g) + 0.5) * (self.area_height_m / g)
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        return np.stack([gx.ravel(), gy.ravel()], axis=-1)

    def clamp_to_area(self, xy_m: FloatArray) -> FloatArray:
        return np.clip(xy_m, [0.0, 0.0], [self.area_width_m, self.area_height_m])


class Planner(ABC):
    """Decides where the UAVs go at each instant. Planners decide on the mean channel (h = 1)."""

    name: ClassVar[str] = "planner"
    # False: the UAVs do not transmit (the `off` reference); scored on the ground network alone
    transmits: bool = True

    def __init__(self, context: PlanningContext) -> None:
        self.context = context

    def reset(self, initial_uav_xy_m: FloatArray) -> None:  # noqa: B027 - optional hook
        """Start of a horizon; the UAVs are at `initial_uav_xy_m`."""

    @abstractmethod
    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        """(U, 2) UE positions and (M, 2) current UAV positions → (M, 2) new UAV positions."""

    def chosen_actions(self) -> ActionArray | None:
        """The discrete action per UAV of the last `plan` (recorded per instant), if it has any."""
        return None


def assign_min_travel(current_xy_m: FloatArray, targets_xy_m: FloatArray) -> NDArray[np.intp]:
    """perm with UAV j → targets[perm[j]] minimising the total horizontal travel (exact).

    `scipy.optimize.linear_sum_assignment` (Jonker–Volgenant) on the Euclidean distances.
    """
    from scipy.optimize import linear_sum_assignment

    cur = np.asarray(current_xy_m, dtype=np.float64)[:, :2]
    tgt = np.asarray(targets_xy_m, dtype=np.float64)[:, :2]
    if len(tgt) != len(cur):
        raise ValueError(f"{len(cur)} UAVs but {len(tgt)} targets")
    cost = np.linalg.norm(cur[:, None, :] - tgt[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    perm = np.empty(len(cur), dtype=np.intp)
    perm[rows] = cols
    return perm


class PerInstantPlanner(Planner):
    """*decide* (UEs, instant → unordered targets) then *assign* (targets → UAVs, min travel).

    `decide` must not depend on where the UAVs are nor on earlier instants: that is what lets
    the horizon be split over workers (`uavctl.distributed`) with bit-identical results.
    """

    def __init__(self, context: PlanningContext) -> None:
        super().__init__(context)
        # import scipy now (~0.5 s), not inside the first instant of a flight
        import scipy.optimize  # noqa: F401

    @abstractmethod
    def decide(self, ue_xy_m: FloatArray, instant: int) -> FloatArray:
        """(U, 2) UE positions at `instant` → (M, 2) target positions, in no particular order."""

    def assign(self, targets_xy_m: FloatArray, uav_xy_m: FloatArray) -> FloatArray:
        """(M, 2) targets → (M, 2) new positions, row j for UAV j, minimal total travel."""
        targets = np.asarray(targets_xy_m, dtype=np.float64)
        return targets[assign_min_travel(np.asarray(uav_xy_m, dtype=np.float64), targets)]

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        return self.assign(self.decide(ue_xy_m, instant), uav_xy_m)


class PolicyPlanner(Planner):
    """A planner that moves each UAV by one discrete action of a policy bundle per instant.

    The controller's in-loop learner works through these methods only (no planner internals).
    """

    @abstractmethod
    def policy_bundle(self) -> PolicyBundle:
        """The bundle being flown (the learner's starting point)."""

    @abstractmethod
    def observation(
        self, uav_xy_m: FloatArray, ue_xy_m: FloatArray, instant: int
    ) -> NDArray[np.float32]:
        """(M, obs_dim) observations the policy acts on at `instant`."""

    @abstractmethod
    def apply_actions(self, uav_xy_m: FloatArray, actions: ActionArray) -> FloatArray:
        """Positions after taking `actions` from `uav_xy_m` (clamped); they become the chosen."""

    @abstractmethod
    def set_weights(self, weights: list[tuple[NDArray[np.float32], NDArray[np.float32]]]) -> None:
        """Act with these network weights from now on (the learner's latest)."""
