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

import argparse
from pathlib import Path

import numpy as np

from uavctl.io import atomic_write_json
from uavctl.netmodel.mobility import MOVES
from uavctl.netmodel.network import MoveScorer
from uavctl.planners import PlanningContext, make_planner, planning_context
from uavctl.planners.reference_trace import exhaustive_trace
from uavctl.policy.action_filter import GainMargin
from uavctl.ratios import mean_window_ratios
from uavctl.resources import cache_dir
from uavctl.scenario import load_scenario
from uavctl.train.evaluate import _windows_on_stride, run_trace
from uavctl.train.reference import initial_positions

STAY = int(np.flatnonzero((MOVES == 0).all(axis=1))[0])


class ProbeGuard:
    """An unguarded bundle's planner within the gain margin, widened by long probes."""

    uses_future_walk = False

    def __init__(
        self, inner: object, ctx: PlanningContext, max_loss_pct: float, theta_pct: float, steps: int
    ) -> None:
        self.inner = inner
        bundle = inner.bundle  # type: ignore[attr-defined]
        assert bundle.action_filter is None, "give the unguarded bundle (the guard is added here)"
        self.guard = GainMargin.for_observation(max_loss_pct, bundle.observation)
        self.network = ctx.network
        self.area = (ctx.area_width_m, ctx.area_height_m)
        self.probes_m = MOVES * ctx.step_m * steps  # row a: action a's direction, L steps out
        self.theta = theta_pct / 100.0
        self.let_through = 0

    def reset(self, initial_uav_xy_m: np.ndarray) -> None:
        self.inner.reset(initial_uav_xy_m)  # type: ignore[attr-defined]

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        obs = self.inner.observation(uav, ue_xy_m, instant)  # type: ignore[attr-defined]
        q = self.inner.bundle.q_values(obs)  # type: ignore[attr-defined]
        allowed = self.guard.allowed(obs)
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
        return self.inner.apply_actions(uav, actions)  # type: ignore[attr-defined]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="scenarios/paper.toml")
    ap.add_argument("--bundle", default="policies/dqn-gain-ens", help="the unguarded bundle")
    ap.add_argument("--seeds", type=int, nargs="+", default=[4, 5, 6])
    ap.add_argument("--max-loss-pct", type=float, default=0.5)
    ap.add_argument("--theta-pct", type=float, nargs="+", default=[1.0])
    ap.add_argument("--probe-steps", type=int, nargs="+", default=[10])
    ap.add_argument("--stride", type=int, default=5, help="the exhaustive's stride (cached)")
    ap.add_argument("--window", type=int, default=50)
    ap.add_argument("--out", type=Path, default=None, help="also write the ratios (JSON)")
    a = ap.parse_args(argv)
    if a.out is not None and a.out.exists():
        ap.error(f"--out {a.out} exists; pick a new path (results are never overwritten)")
    scenario = load_scenario(a.scenario)
    ctx = planning_context(scenario)
    initial = initial_positions(scenario)
    n_t, k = scenario.instants, a.stride
    settings = [("guard", 1e9, 1)] + [
        (f"theta={t:g}%,L={s}", t, s) for t in a.theta_pct for s in a.probe_steps
    ]
    result: dict[str, dict[str, object]] = {}
    for label, theta, steps in settings:
        ratios, windows, through = [], [], []
        for seed in a.seeds:
            walk = scenario.ue_trajectory(n_t, seed)
            inner = make_planner(f"dqn:{a.bundle}", ctx, scenario)
            planner = ProbeGuard(inner, ctx, a.max_loss_pct, theta, steps)
            rates = run_trace(planner, scenario, walk, initial, seed)["sum_rate_bps"]
            ref = exhaustive_trace(scenario, seed, seed, n_t, cache_dir(), stride=k).sum_rate_bps
            ratios.append(float(rates[::k].mean() / ref.mean()))
            windows.append(_windows_on_stride(rates[::k], ref, a.window, k, n_t))
            through.append(planner.let_through)
        mean_w = mean_window_ratios(windows)
        result[label] = {
            "ratio_to_exhaustive_per_seed": ratios,
            "ratio_to_exhaustive": float(np.mean(ratios)),
            "window_ratios_to_exhaustive": mean_w,
            "let_through_per_seed": through,
        }
        print(
            f"{label:>16}: {np.mean(ratios):.4f} of the exhaustive, worst walk {min(ratios):.3f} "
            f"({', '.join(f'{r:.3f}' for r in ratios)}); windows "
            + " ".join(f"{w['ratio']:.3f}" for w in mean_w)
            + f"; let through {through}",
            flush=True,
        )
    if a.out is not None:
        atomic_write_json(a.out, {"args": {k2: str(v) for k2, v in vars(a).items()}, **result})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
