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

from uavctl.netmodel.mobility import MOVES
from uavctl.netmodel.network import CandidateScorer
from uavctl.planners.base import FloatArray, Planner, PlanningContext
from uavctl.planners.registry import register_planner

STAY = int(np.flatnonzero((MOVES == 0).all(axis=1))[0])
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
        uav = np.array(uav_xy_m, dtype=np.float64)[:, :2]
        m, n_moves = len(uav), len(self._moves_m)
        # every UAV's five positions as candidates of one scorer (path losses once); UAV j's
        # moves are scored with the UAVs before it at their chosen positions, the rest in place
        points = self.context.clamp_to_area(uav[:, None, :] + self._moves_m[None])
        scorer = CandidateScorer(self.context.network, ue_xy_m, points.reshape(-1, 2))
        chosen = np.arange(m) * n_moves + STAY
        actions = np.full(m, STAY, dtype=np.int64)
        for j in range(m):
            mine = np.arange(j * n_moves, (j + 1) * n_moves)
            rates = scorer.score_appended(np.delete(chosen, j), mine, layout_uavs=m)
            best = int(np.argmax(rates))
            if rates[best] <= rates[STAY] * (1.0 + MIN_RELATIVE_GAIN):
                best = STAY  # ties and clamped moves (at the area's edge) stay
            actions[j] = best
            chosen[j] = mine[best]
        self._last_actions = actions
        return points[np.arange(m), actions].copy()

    def chosen_actions(self) -> np.ndarray | None:
        """The move index each UAV took at the last instant (`MOVES` order)."""
        return self._last_actions
