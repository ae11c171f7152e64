"""A guard that lets a blocked move through when a long move that way pays (docs/dqn.md, "A
guard that looks past the valley"). Not a product planner; it measures whether the shipped
guard's failures on some walks are the myopic margin.

The shipped `dqn-gain-guard` is the `dqn-gain-ens` ensemble within a `gain-margin` filter: a UAV
may take only a move whose immediate gain is within 0.5 points of its best move's. On some
walks that filter holds a UAV on the wrong side of a valley (walk 11: it sends one UAV east,
away from the gathering crowd, where the ensemble alone sends it west). Here, each instant and
for each UAV whose ensemble-greedy move the margin blocks, that move's direction is probed L
steps out (the UAV alone, the others in place, mean channel, the UEs of this instant); if the
probe beats staying by more than THETA percent of the sum rate, the move is allowed as well.
Among the allowed moves the ensemble's Q-values choose, as in the shipped guard. With THETA
large it is the shipped guard exactly (checked: the `guard` row).

    python bench/probe_guard.py --seeds 4 5 6 7 8 9 10 11 12 --theta-pct 1.0 --probe-steps 10
"""

from __future__ import annotations

import numpy as np
from rule_walks import GuardRule, Walks, parser

from uavctl.netmodel.mobility import MOVES, STAY
from uavctl.netmodel.network import MoveScorer
from uavctl.planners import PlanningContext, make_planner


class ProbeGuard(GuardRule):
    """An unguarded bundle's planner within the gain margin, widened by long probes."""

    def __init__(
        self, inner: object, ctx: PlanningContext, max_loss_pct: float, theta_pct: float, steps: int
    ) -> None:
        super().__init__(inner, ctx, max_loss_pct)
        self.probes_m = MOVES * ctx.step_m * steps  # row a: action a's direction, L steps out
        self.theta = theta_pct / 100.0
        self.let_through = 0

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        uav, q, allowed = self.seen(ue_xy_m, uav_xy_m, instant)
        greedy = np.argmax(q, axis=1)
        blocked = ~allowed[np.arange(len(uav)), greedy]
        if blocked.any():
            scorer = MoveScorer(self.network, ue_xy_m, uav, self.probes_m, self.area)
            rates = scorer.rates_alone(STAY)  # (M, 5): each direction L steps out, alone
            for j in np.flatnonzero(blocked):
                if rates[j, greedy[j]] > rates[j, STAY] * (1.0 + self.theta):
                    allowed[j, greedy[j]] = True
                    self.let_through += 1
        actions = np.argmax(np.where(allowed, q, -np.inf), axis=1)
        return self.inner.apply_actions(uav, actions)


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__, "policies/dqn-gain-ens")
    ap.add_argument("--max-loss-pct", type=float, default=0.5)
    ap.add_argument("--theta-pct", type=float, nargs="+", default=[1.0])
    ap.add_argument("--probe-steps", type=int, nargs="+", default=[10])
    a = ap.parse_args(argv)
    walks = Walks(ap, a)
    ctx, sc = walks.ctx, walks.scenario
    settings = [("guard", 1e9, 1)] + [
        (f"theta={t:g}%,L={s}", t, s) for t in a.theta_pct for s in a.probe_steps
    ]
    for label, theta, steps in settings:
        walks.measure(
            label,
            lambda theta=theta, steps=steps: ProbeGuard(
                make_planner(f"dqn:{a.bundle}", ctx, sc), ctx, a.max_loss_pct, theta, steps
            ),
            "let_through",
        )
    return walks.write()


if __name__ == "__main__":
    raise SystemExit(main())
