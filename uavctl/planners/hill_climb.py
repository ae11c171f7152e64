"""`hill-climb`: the myopic mover, a causal baseline that every learned policy must beat.

Every instant each UAV in turn (fleet order, the paper's "sequential manner") takes the one of
its five moves (±x, ±y, stay: one scenario step) that gives the highest mean-channel sum rate on
the current UE snapshot, with the UAVs before it already moved and the ones after it still in
place. A move is taken only when it raises the sum rate (ties stay), so the sum rate at the
snapshot never falls. No learning, no forecast, no memory: it is what a DQN's reward alone asks
for, followed exactly (the network model scores the moves, as the controller's ground model
does), and it follows any crowd that moves slower than one step per instant. It cannot leave a
local optimum or anticipate a crowd's turn; a learned policy is worth flying only where it
beats this (docs/dqn.md).
"""

from __future__ import annotations

import numpy as np

from uavctl.netmodel.mobility import MOVES, STAY
from uavctl.netmodel.network import MoveScorer
from uavctl.planners.base import FloatArray, Planner, PlanningContext
from uavctl.planners.registry import register_planner

# a move must beat staying by this relative margin: mean-channel sum rates of one configuration
# agree to ~1e-15, a 50 m move changes them by ~1e-4 or more (uavctl.netmodel.reward)
MIN_RELATIVE_GAIN = 1e-9


@register_planner(
    "hill-climb",
    "causal baseline: each UAV in turn takes its best one-step move on the current snapshot",
)
class HillClimbPlanner(Planner):
    name = "hill-climb"

    def __init__(self, context: PlanningContext) -> None:
        super().__init__(context)
        self._moves_m = MOVES * context.step_m  # (5, 2), the action order of the policies
        self._last_actions: np.ndarray | None = None

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        ctx = self.context
        area = (ctx.area_width_m, ctx.area_height_m)
        moves = MoveScorer(ctx.network, ue_xy_m, uav_xy_m, self._moves_m, area)
        # UAV j's moves are scored with the UAVs before it at their chosen moves, the rest staying
        actions = np.full(moves.n_uavs, STAY, dtype=np.int64)
        for j in range(moves.n_uavs):
            rates = moves.rates(j, actions)
            best = int(np.argmax(rates))
            if rates[best] <= rates[STAY] * (1.0 + MIN_RELATIVE_GAIN):
                best = STAY  # ties and clamped moves (at the area's edge) stay
            actions[j] = best
        self._last_actions = actions
        return moves.points_xy_m[np.arange(moves.n_uavs), actions].copy()

    def chosen_actions(self) -> np.ndarray | None:
        """The move index each UAV took at the last instant (`MOVES` order)."""
        return self._last_actions
