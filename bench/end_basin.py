"""Where `dqn-gain-lead-counts` loses to the blind planned route: two decision-time rules around
its rule (`bench/split_forecast.py --filter-on inputs`: counts on the L-instant forecast, move
gains and guard on the present UEs). Not product planners; each asks one question.

- `phase-hold:T`: the network's instant phase held at T after instant T. Does the last window's
  loss (450–500) come from what the network learned about the end of the horizon?
- `escape:P,G[,PLANNER[,forecast]]`: every P instants the grid exhaustive (about 1 s, so not
  a 1 ms decision), or PLANNER (e.g. `local`, the grid local search, ~15 ms), at the present
  UEs; where it beats the UAVs' configuration by more than G (mean channel, a share; with
  `forecast`, on the forecast UEs too), each UAV flies one step an instant to its point of it
  (matched by least travel), past the network and the guard. Is the loss a basin that a global
  look would leave?

    python bench/end_basin.py --seeds 4 5 6 7 8 9 10 11 12 --rule phase-hold:450 escape:50,0.04
    python bench/end_basin.py --seeds 4 --positions-at 400 450 480 499   # where they stand
"""

from __future__ import annotations

import itertools

import numpy as np
from rule_walks import Walks, parser
from split_forecast import SplitForecast

from uavctl.netmodel.network import evaluate
from uavctl.planners import PlanningContext, make_planner
from uavctl.train.evaluate import run_trace


class PhaseHold(SplitForecast):
    """The counts rule with the network's phase input held at `hold_instant` after it."""

    def __init__(
        self,
        inner: object,
        ctx: PlanningContext,
        margin: float,
        hold_instant: int,
        lead: int,
        history: int,
    ) -> None:
        super().__init__(inner, ctx, margin, lead, history, "inputs")
        self.hold_instant = hold_instant
        self.instants = ctx.instants
        names = [c.name for c in self.inner.bundle.observation.components]
        sizes = [c.size for c in self.inner.bundle.observation.components]
        self.phase_at = sum(sizes[: names.index("phase")])
        self.held = 0  # instants with the phase held

    def reset(self, initial_uav_xy_m: np.ndarray) -> None:
        super().reset(initial_uav_xy_m)
        self.held = 0

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        if instant <= self.hold_instant:
            return super().plan(ue_xy_m, uav_xy_m, instant)
        self.held += 1
        observation = self.inner.observation
        phase = 2.0 * self.hold_instant / max(self.instants - 1, 1) - 1.0

        def held(uav: np.ndarray, ue: np.ndarray, t: int) -> np.ndarray:
            obs = observation(uav, ue, t)
            obs[:, self.phase_at] = phase
            return obs

        self.inner.observation = held
        try:
            return super().plan(ue_xy_m, uav_xy_m, instant)
        finally:
            del self.inner.observation  # back to the class's method


class Escape(SplitForecast):
    """The counts rule; every `period` instants a look at a grid planner's configuration."""

    def __init__(
        self,
        inner: object,
        ctx: PlanningContext,
        margin: float,
        period: int,
        min_gain: float,
        lead: int,
        history: int,
        exhaustive: object,
        on_forecast_too: bool = False,
    ) -> None:
        super().__init__(inner, ctx, margin, lead, history, "inputs")
        self.period, self.min_gain, self.exhaustive = period, min_gain, exhaustive
        self.on_forecast_too = on_forecast_too  # the look must also win on the forecast UEs
        self.last_seen: np.ndarray | None = None
        seen = self.forecaster.seen

        def recorded(instant: int, ue: np.ndarray) -> np.ndarray:
            self.last_seen = seen(instant, ue)
            return self.last_seen

        self.forecaster.seen = recorded  # type: ignore[method-assign]
        self.step_m = ctx.step_m
        self.clamp = ctx.clamp_to_area
        self.target: np.ndarray | None = None
        self.escapes = 0  # how often the UAVs set off for the exhaustive's configuration

    def reset(self, initial_uav_xy_m: np.ndarray) -> None:
        super().reset(initial_uav_xy_m)
        self.target, self.escapes = None, 0

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        ue = np.asarray(ue_xy_m, dtype=np.float64)[:, :2]
        planned = super().plan(ue_xy_m, uav_xy_m, instant)  # keeps the forecast's history
        if self.target is None and instant > 0 and instant % self.period == 0:
            best = np.asarray(self.exhaustive.plan(ue_xy_m, uav, instant))[:, :2]  # type: ignore[attr-defined]
            order = min(
                itertools.permutations(range(len(best))),
                key=lambda p: float(np.abs(best[list(p)] - uav).sum()),
            )
            best = best[list(order)]
            crowds = [ue]
            if self.on_forecast_too and self.last_seen is not None:
                crowds.append(np.asarray(self.last_seen, dtype=np.float64)[:, :2])
            if all(
                evaluate(self.network, c, best, None).sum_rate_bps
                > evaluate(self.network, c, uav, None).sum_rate_bps * (1 + self.min_gain)
                for c in crowds
            ):
                self.target = best
                self.escapes += 1
        if self.target is None:
            return planned
        to_go = self.target - uav
        move = np.zeros_like(uav)
        for i, (dx, dy) in enumerate(to_go):
            axis = 0 if abs(dx) >= abs(dy) else 1
            if abs(to_go[i, axis]) >= self.step_m / 2:
                move[i, axis] = np.sign(to_go[i, axis]) * min(self.step_m, abs(to_go[i, axis]))
        if not move.any():
            self.target = None
            return planned
        return self.clamp(uav + move)


def positions(walks: Walks, bundle: str, instants: list[int], margin: float, lead: int,
              history: int) -> None:  # fmt: skip
    """The counts rule's UAVs and the grid exhaustive's at some instants of the first walk."""
    ctx, sc = walks.ctx, walks.scenario
    seed = walks.args.seeds[0]
    walk = sc.ue_trajectory(sc.instants, seed)
    rule = SplitForecast(make_planner(f"dqn:{bundle}", ctx, sc), ctx, margin, lead, history,
                         "inputs")  # fmt: skip
    tracks = run_trace(rule, sc, walk, walks.initial, seed)["uav_xy_m"]
    exhaustive = make_planner("exhaustive", ctx, sc)
    lattice = make_planner("exhaustive-lattice", ctx, sc)
    for t in instants:
        best = np.asarray(exhaustive.plan(walk[t], tracks[t - 1], t))[:, :2]  # type: ignore[attr-defined]
        refined = np.asarray(lattice.plan(walk[t], tracks[t - 1], t))[:, :2]  # type: ignore[attr-defined]
        ue = walk[t][:, :2]
        grid_bps = evaluate(ctx.network, ue, best, None).sum_rate_bps
        ratio = evaluate(ctx.network, ue, tracks[t], None).sum_rate_bps / grid_bps
        off_grid = evaluate(ctx.network, ue, refined, None).sum_rate_bps / grid_bps
        print(
            f"walk {seed}, instant {t}: rule / exhaustive {ratio:.3f}, lattice-refined / "
            f"exhaustive {off_grid:.3f} (mean channel)"
        )
        print("  rule      ", np.round(tracks[t]).astype(int).tolist())
        print("  exhaustive", np.round(best).astype(int).tolist(), flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__, "policies/dqn-gain-ens")
    ap.add_argument("--max-loss-pct", type=float, default=0.5)
    ap.add_argument("--lead-instants", type=int, default=20)
    ap.add_argument("--history-instants", type=int, default=30)
    ap.add_argument(
        "--rule", nargs="+", default=[], help="phase-hold:T or escape:P,G[,PLANNER[,forecast]]"
    )
    ap.add_argument("--positions-at", type=int, nargs="+", default=[], metavar="INSTANT")
    a = ap.parse_args(argv)
    walks = Walks(ap, a)
    ctx, sc = walks.ctx, walks.scenario
    if a.positions_at:
        positions(walks, a.bundle, a.positions_at, a.max_loss_pct, a.lead_instants,
                  a.history_instants)  # fmt: skip
    for rule in a.rule:
        kind, _, setting = rule.partition(":")
        if kind == "phase-hold":
            walks.measure(
                rule,
                lambda t=int(setting): PhaseHold(
                    make_planner(f"dqn:{a.bundle}", ctx, sc),
                    ctx,
                    a.max_loss_pct,
                    t,
                    a.lead_instants,
                    a.history_instants,
                ),
                "held",
            )
        elif kind == "escape":
            period, gain, *look = setting.split(",")
            walks.measure(
                rule,
                lambda p=int(period), g=float(gain), look=look: Escape(
                    make_planner(f"dqn:{a.bundle}", ctx, sc),
                    ctx,
                    a.max_loss_pct,
                    p,
                    g,
                    a.lead_instants,
                    a.history_instants,
                    make_planner((look or ["exhaustive"])[0], ctx, sc),
                    "forecast" in look[1:],
                ),
                "escapes",
            )
        else:
            ap.error(f"--rule {rule!r}: expected phase-hold:T or escape:P,G[,PLANNER]")
    return walks.write()


if __name__ == "__main__":
    raise SystemExit(main())
