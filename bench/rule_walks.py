"""What the rule benches share (`long_probe.py`, `probe_guard.py`, `reform.py`): the common
arguments, one setting flown over the walks and scored against the grid exhaustive at its every
`stride`-th instant (cached), full horizon and per window as `uavctl.train.evaluate` reports
them, one printed line a setting, and the results written once, atomically."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.io import atomic_write_json
from uavctl.planners import PlanningContext, planning_context
from uavctl.planners.reference_trace import exhaustive_trace
from uavctl.policy.action_filter import GainMargin
from uavctl.ratios import mean_window_ratios
from uavctl.resources import cache_dir
from uavctl.scenario import Scenario
from uavctl.train.evaluate import _windows_on_stride, run_trace
from uavctl.train.reference import initial_positions
from uavctl.variants import load_variant


def parser(doc: str, bundle: str) -> argparse.ArgumentParser:
    """The arguments every rule bench takes; each adds its own settings."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--scenario", default="scenarios/paper.toml", help="a file or variant:N")
    ap.add_argument("--bundle", default=bundle)
    ap.add_argument("--seeds", type=int, nargs="+", default=[4, 5, 6])
    ap.add_argument("--stride", type=int, default=5, help="the exhaustive's stride (cached)")
    ap.add_argument("--window", type=int, default=50)
    ap.add_argument("--out", type=Path, default=None, help="also write the ratios (JSON)")
    return ap


class Walks:
    """The scenario of a parsed command line and its walks, scored one setting at a time."""

    def __init__(self, ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
        if args.out is not None and args.out.exists():
            ap.error(f"--out {args.out} exists; pick a new path (results are never overwritten)")
        self.args = args
        self.scenario: Scenario = load_variant(args.scenario)
        self.ctx: PlanningContext = planning_context(self.scenario)
        self.initial = initial_positions(self.scenario)
        self.result: dict[str, dict[str, object]] = {}

    def measure(self, label: str, planner_for: Callable[[], Any], count: str) -> None:
        """Fly a fresh `planner_for()` on every walk; `count` names the planner's attribute
        that says how often the rule acted (reported per walk)."""
        sc, a = self.scenario, self.args
        n_t, k = sc.instants, a.stride
        ratios, windows, counts = [], [], []
        for seed in a.seeds:
            planner = planner_for()
            walk = sc.ue_trajectory(n_t, seed)
            rates = run_trace(planner, sc, walk, self.initial, seed)["sum_rate_bps"]
            ref = exhaustive_trace(sc, seed, seed, n_t, cache_dir(), stride=k).sum_rate_bps
            ratios.append(float(rates[::k].mean() / ref.mean()))
            windows.append(_windows_on_stride(rates[::k], ref, a.window, k, n_t))
            extras = getattr(planner, "extra_metrics", None) or {}
            counts.append(getattr(planner, count, extras.get(count, 0)))
        mean_w = mean_window_ratios(windows)
        self.result[label] = {
            "ratio_to_exhaustive_per_seed": ratios,
            "ratio_to_exhaustive": float(np.mean(ratios)),
            "window_ratios_to_exhaustive": mean_w,
            f"{count}_per_seed": counts,
        }
        print(
            f"{label:>24}: {np.mean(ratios):.4f} of the exhaustive, worst walk {min(ratios):.3f} "
            f"({', '.join(f'{r:.3f}' for r in ratios)}); windows "
            + " ".join(f"{w['ratio']:.3f}" for w in mean_w)
            + f"; {count} {counts}",
            flush=True,
        )

    def write(self) -> int:
        if self.args.out is not None:
            args = {k: str(v) for k, v in vars(self.args).items()}
            atomic_write_json(self.args.out, {"args": args, **self.result})
        return 0


class GuardRule:
    """What the guard rules share (`probe_guard.py`, `joint_guard.py`): an unguarded bundle's
    planner, the shipped guard's margin rebuilt here, and each instant's observation, Q-values
    and allowed moves; a rule then picks the moves and flies them through the inner planner."""

    uses_future_walk = False

    def __init__(self, inner: Any, ctx: PlanningContext, max_loss_pct: float) -> None:
        self.inner = inner
        bundle = inner.bundle
        assert bundle.action_filter is None, "give the unguarded bundle (the guard is added here)"
        self.guard = GainMargin.for_observation(max_loss_pct, bundle.observation)
        self.network = ctx.network
        self.area = (ctx.area_width_m, ctx.area_height_m)

    def reset(self, initial_uav_xy_m: np.ndarray) -> None:
        self.inner.reset(initial_uav_xy_m)

    def seen(
        self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(UAV positions, Q-values, allowed moves) at this instant."""
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        obs = self.inner.observation(uav, ue_xy_m, instant)
        return uav, self.inner.bundle.q_values(obs), self.guard.allowed(obs)
