"""The shipped policy fed the UEs where they will be: each UE's position forecast H instants
ahead at its mean velocity over the last W instants (docs/dqn.md, "Leading the crowd"). Not a
product planner; it measures whether the guard's late arrival at the gathering is an input it
could be given at decision time, without training.

Each instant the bundle's observation (move gains included, so the guard filters on the
forecast too) is taken on x_ue(t) + H · (x_ue(t) − x_ue(t − W)) / W, clipped to the area, with
the instant input at t. With H = 0 it is the shipped bundle exactly (the `H=0` row). The
forecast reads only the walk's past.

    python bench/lead_forecast.py --seeds 4 5 6 --lead-instants 0 5 10 20 --history-instants 5
"""

from __future__ import annotations

import numpy as np
from rule_walks import Walks, parser

from uavctl.planners import PlanningContext, make_planner


class LeadForecast:
    """A bundle's planner that sees the UEs at a constant-velocity forecast."""

    uses_future_walk = False

    def __init__(
        self, inner: object, ctx: PlanningContext, lead_instants: int, history_instants: int
    ) -> None:
        self.inner = inner
        self.area = np.array([ctx.area_width_m, ctx.area_height_m])
        self.lead = int(lead_instants)
        self.history = int(history_instants)
        self.past: list[np.ndarray] = []
        self.forecasts = 0  # instants where a forecast (not the present) was fed

    def reset(self, initial_uav_xy_m: np.ndarray) -> None:
        self.past = []
        self.inner.reset(initial_uav_xy_m)  # type: ignore[attr-defined]

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        ue = np.asarray(ue_xy_m, dtype=np.float64)[:, :2]
        self.past.append(ue.copy())
        self.past = self.past[-(self.history + 1) :]
        seen = ue
        if self.lead > 0 and len(self.past) > self.history:
            velocity = (ue - self.past[0]) / self.history  # m an instant, per UE
            seen = np.clip(ue + self.lead * velocity, 0.0, self.area)
            self.forecasts += 1
        return self.inner.plan(seen, uav_xy_m, instant)  # type: ignore[attr-defined]


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__, "policies/dqn-gain-guard")
    ap.add_argument("--lead-instants", type=int, nargs="+", default=[0, 10])
    ap.add_argument("--history-instants", type=int, nargs="+", default=[5])
    a = ap.parse_args(argv)
    walks = Walks(ap, a)
    ctx, sc = walks.ctx, walks.scenario
    for lead in a.lead_instants:
        for history in a.history_instants if lead > 0 else [1]:
            walks.measure(
                f"H={lead},W={history}" if lead > 0 else "H=0",
                lambda lead=lead, history=history: LeadForecast(
                    make_planner(f"dqn:{a.bundle}", ctx, sc), ctx, lead, history
                ),
                "forecasts",
            )
    return walks.write()


if __name__ == "__main__":
    raise SystemExit(main())
