"""A fleet-level guard: the UAVs' moves chosen together, each within its own gain margin and
the joint move within a margin of the best joint move's sum rate (docs/dqn.md, "Moves chosen
together"). Not a product planner; it measures whether the shipped guard loses where moves that
are each fine alone lose together (two UAVs stepping toward one crowd).

The shipped `dqn-gain-guard` lets each UAV take its greedy move among those within 0.5 points of
its best move's gain, the others in place. Here, each instant, every combination of the UAVs'
allowed moves (at most 5^M; 1–3 a UAV in practice) is scored with all of them applied at once
(mean channel, this instant's UEs); the combinations within JOINT percent of the best one's sum
rate are kept, and among those the one with the largest sum of the UAVs' Q-values is flown. With
JOINT large that is each UAV's own greedy allowed move: the shipped guard exactly (checked: the
`guard` row).

    python bench/joint_guard.py --seeds 4 5 6 --joint-pct 0.5 1.0 2.0
"""

from __future__ import annotations

import itertools

import numpy as np
from rule_walks import GuardRule, Walks, parser

from uavctl.netmodel.mobility import MOVES
from uavctl.netmodel.network import MoveScorer
from uavctl.planners import PlanningContext, make_planner


class JointGuard(GuardRule):
    """An unguarded bundle's planner within the gain margin, its moves chosen jointly."""

    def __init__(
        self, inner: object, ctx: PlanningContext, max_loss_pct: float, joint_pct: float
    ) -> None:
        super().__init__(inner, ctx, max_loss_pct)
        self.moves_m = MOVES * ctx.step_m
        self.joint = joint_pct / 100.0
        self.overruled = 0  # instants where the joint choice differs from the per-UAV one

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        uav, q, allowed = self.seen(ue_xy_m, uav_xy_m, instant)
        alone = np.argmax(np.where(allowed, q, -np.inf), axis=1)
        n = len(uav)
        combos = np.array(list(itertools.product(*(np.flatnonzero(row) for row in allowed))))
        if len(combos) > 1:
            scorer = MoveScorer(self.network, ue_xy_m, uav, self.moves_m, self.area)
            configs = combos + np.arange(n) * len(self.moves_m)
            rates = scorer._scorer.score(configs)  # bench only: the joint configurations
            kept = rates >= rates.max() * (1.0 - self.joint)
            q_sum = q[np.arange(n), combos].sum(axis=1)
            actions = combos[int(np.argmax(np.where(kept, q_sum, -np.inf)))]
        else:
            actions = alone
        if (actions != alone).any():
            self.overruled += 1
        return self.inner.apply_actions(uav, actions)


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__, "policies/dqn-gain-ens")
    ap.add_argument("--max-loss-pct", type=float, default=0.5)
    ap.add_argument("--joint-pct", type=float, nargs="+", default=[0.5, 1.0])
    a = ap.parse_args(argv)
    walks = Walks(ap, a)
    ctx, sc = walks.ctx, walks.scenario
    settings = [("guard", 1e9)] + [(f"joint={j:g}%", j) for j in a.joint_pct]
    for label, joint in settings:
        walks.measure(
            label,
            lambda joint=joint: JointGuard(
                make_planner(f"dqn:{a.bundle}", ctx, sc), ctx, a.max_loss_pct, joint
            ),
            "overruled",
        )
    return walks.write()


if __name__ == "__main__":
    raise SystemExit(main())
