"""A rule on top of a bundle: act on long probes (docs/dqn.md, "The other windows the guard
loses"). Not a product planner; it measures whether the present holds what the guard misses.

Each instant, after the bundle has chosen, each UAV also scores a move of L steps in each of
the four directions (the others where they are now, on the mean channel, the UEs of this
instant). If the best probe beats the bundle's choice for that UAV (the others in place) by
more than THETA percent of the sum rate, the UAV takes one step that way instead.
Ratios to the grid exhaustive over its every `--stride`-th instant (cached), full horizon and
per 50-instant window, as `uavctl.train.evaluate` reports them.

    python bench/long_probe.py --seeds 4 5 6 --theta-pct 1.0 --probe-steps 10
"""

from __future__ import annotations

import numpy as np
from rule_walks import Walks, parser

from uavctl.netmodel.network import sum_rate
from uavctl.planners import PlanningContext, make_planner

DIRECTIONS = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


class LongProbe:
    """The bundle's planner, overridden per UAV where a long probe is better by > theta."""

    uses_future_walk = False

    def __init__(self, inner: object, ctx: PlanningContext, theta_pct: float, steps: int) -> None:
        self.inner = inner
        self.network = ctx.network
        self.step_m = ctx.step_m
        self.high = np.array([ctx.area_width_m, ctx.area_height_m])
        self.theta = theta_pct / 100.0
        self.steps = steps
        self.overrides = 0

    def reset(self, initial_uav_xy_m: np.ndarray) -> None:
        self.inner.reset(initial_uav_xy_m)  # type: ignore[attr-defined]

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        uav = np.asarray(uav_xy_m, dtype=np.float64)
        out = np.array(self.inner.plan(ue_xy_m, uav, instant), dtype=np.float64)  # type: ignore[attr-defined]
        for j in range(len(uav)):
            chosen = uav.copy()
            chosen[j] = out[j]
            best = sum_rate(self.network, ue_xy_m, chosen) * (1.0 + self.theta)
            way = None
            for d in DIRECTIONS:
                probe = uav.copy()
                probe[j] = np.clip(uav[j] + d * self.step_m * self.steps, 0.0, self.high)
                value = sum_rate(self.network, ue_xy_m, probe)
                if value > best:
                    best, way = value, d
            if way is not None:
                out[j] = np.clip(uav[j] + way * self.step_m, 0.0, self.high)
                self.overrides += 1
        return out


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__, "policies/dqn-gain-guard")
    ap.add_argument("--theta-pct", type=float, default=1.0)
    ap.add_argument("--probe-steps", type=int, default=10)
    a = ap.parse_args(argv)
    walks = Walks(ap, a)
    ctx, sc = walks.ctx, walks.scenario
    walks.measure("bundle", lambda: make_planner(f"dqn:{a.bundle}", ctx, sc), "overrides")
    walks.measure(
        "long-probe",
        lambda: LongProbe(
            make_planner(f"dqn:{a.bundle}", ctx, sc), ctx, a.theta_pct, a.probe_steps
        ),
        "overrides",
    )
    return walks.write()


if __name__ == "__main__":
    raise SystemExit(main())
