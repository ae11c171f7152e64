"""The forecast for the values, the present for the guard: the unguarded bundle's Q-values read
the UEs at the product's constant-velocity forecast (L instants ahead at the mean velocity of the
last W), while the guard's margin is taken on the move gains of the UEs where they are now. Not a
product planner: it asks whether a longer lead, which brings the UAVs to a gathering in time but
takes them out of it too early (`bench/flow_forecast.py`), can keep the first without the second,
since leaving a crowd early loses sum rate now and the present-gain guard would block it.

    python bench/split_forecast.py --seeds 4 5 6 7 8 9 10 11 12 --lead-instants 5 10 20 \
        --history-instants 10 --filter-on present forecast
"""

from __future__ import annotations

import numpy as np
from rule_walks import GuardRule, Walks, parser

from uavctl.planners import PlanningContext, make_planner
from uavctl.policy.observation import move_gains
from uavctl.policy.ue_forecast import UEForecast


class SplitForecast(GuardRule):
    """Q on the forecast UEs; the guard's allowed moves on the forecast or on the present."""

    def __init__(
        self,
        inner: object,
        ctx: PlanningContext,
        max_loss_pct: float,
        lead: int,
        history: int,
        filter_on: str,
    ) -> None:
        super().__init__(inner, ctx, max_loss_pct)
        self.forecaster = UEForecast(lead, history).forecaster(self.area)
        self.filter_on = filter_on
        self.overruled = 0  # UAV-instants where the two guards disagree on the chosen move

    def reset(self, initial_uav_xy_m: np.ndarray) -> None:
        super().reset(initial_uav_xy_m)
        self.forecaster.reset()

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        ue = np.asarray(ue_xy_m, dtype=np.float64)[:, :2]
        seen = self.forecaster.seen(instant, ue)
        if self.filter_on == "inputs":  # the present gains as the network's inputs too
            uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
            gains = move_gains(self.inner._spec, uav[None], ue[None])[0].astype(np.float32)
            obs = self.inner.observation(uav, seen, instant)
            start = self.guard.gain_start
            obs[:, start : start + 5] = gains
            q = self.inner.bundle.q_values(obs)
            allowed = self.guard.allowed(obs)
        else:
            uav, q, allowed = self.seen(seen, uav_xy_m, instant)
        if self.filter_on == "present":
            gains = move_gains(self.inner._spec, uav[None], ue[None])[0].astype(np.float32)
            now = gains >= gains.max(axis=1, keepdims=True) - np.float32(self.guard.margin)
            pick_f = np.argmax(np.where(allowed, q, -np.inf), axis=1)
            pick_n = np.argmax(np.where(now, q, -np.inf), axis=1)
            self.overruled += int((pick_f != pick_n).sum())
            allowed = now
        actions = np.argmax(np.where(allowed, q, -np.inf), axis=1)
        return self.inner.apply_actions(uav, actions)


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__, "policies/dqn-gain-ens")
    ap.add_argument("--max-loss-pct", type=float, default=0.5)
    ap.add_argument("--lead-instants", type=int, nargs="+", default=[5, 10, 20])
    ap.add_argument("--history-instants", type=int, nargs="+", default=[10])
    ap.add_argument("--filter-on", nargs="+", choices=["present", "forecast", "inputs"],
                    default=["present", "forecast"])  # fmt: skip
    a = ap.parse_args(argv)
    walks = Walks(ap, a)
    ctx, sc = walks.ctx, walks.scenario
    for filter_on in a.filter_on:
        for lead in a.lead_instants:
            for history in a.history_instants:
                walks.measure(
                    f"L={lead},W={history},guard on {filter_on}",
                    lambda lead=lead, history=history, filter_on=filter_on: SplitForecast(
                        make_planner(f"dqn:{a.bundle}", ctx, sc),
                        ctx,
                        a.max_loss_pct,
                        lead,
                        history,
                        filter_on,
                    ),
                    "overruled",
                )
    return walks.write()


if __name__ == "__main__":
    raise SystemExit(main())
