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

import argparse
from pathlib import Path

import numpy as np

from uavctl.io import atomic_write_json
from uavctl.netmodel.network import sum_rate
from uavctl.planners import PlanningContext, make_planner, planning_context
from uavctl.planners.reference_trace import exhaustive_trace
from uavctl.ratios import mean_window_ratios
from uavctl.resources import cache_dir
from uavctl.scenario import load_scenario
from uavctl.train.evaluate import _windows_on_stride, run_trace
from uavctl.train.reference import initial_positions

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
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="scenarios/paper.toml")
    ap.add_argument("--bundle", default="policies/dqn-gain-guard")
    ap.add_argument("--seeds", type=int, nargs="+", default=[4, 5, 6])
    ap.add_argument("--theta-pct", type=float, default=1.0)
    ap.add_argument("--probe-steps", type=int, default=10)
    ap.add_argument("--stride", type=int, default=5, help="the exhaustive's stride (cached)")
    ap.add_argument("--window", type=int, default=50)
    ap.add_argument("--out", type=Path, default=None, help="also write the ratios (JSON)")
    a = ap.parse_args(argv)
    if a.out is not None and a.out.exists():
        ap.error(f"--out {a.out} exists; pick a new path (results are never overwritten)")
    scenario = load_scenario(a.scenario)
    ctx = planning_context(scenario)
    initial = initial_positions(scenario)
    n_t = scenario.instants
    k = a.stride
    result: dict[str, dict[str, object]] = {}
    for label in ("bundle", "long-probe"):
        ratios, windows, overrides = [], [], []
        for seed in a.seeds:
            walk = scenario.ue_trajectory(n_t, seed)
            inner = make_planner(f"dqn:{a.bundle}", ctx, scenario)
            planner = (
                inner if label == "bundle" else LongProbe(inner, ctx, a.theta_pct, a.probe_steps)
            )
            rates = run_trace(planner, scenario, walk, initial, seed)["sum_rate_bps"]
            ref = exhaustive_trace(scenario, seed, seed, n_t, cache_dir(), stride=k).sum_rate_bps
            ratios.append(float(rates[::k].mean() / ref.mean()))
            windows.append(_windows_on_stride(rates[::k], ref, a.window, k, n_t))
            overrides.append(getattr(planner, "overrides", 0))
        mean_w = mean_window_ratios(windows)
        result[label] = {
            "ratio_to_exhaustive_per_seed": ratios,
            "ratio_to_exhaustive": float(np.mean(ratios)),
            "window_ratios_to_exhaustive": mean_w,
            "overrides_per_seed": overrides,
        }
        print(
            f"{label:>10}: {np.mean(ratios):.4f} of the exhaustive "
            f"({', '.join(f'{r:.3f}' for r in ratios)}); windows "
            + " ".join(f"{w['ratio']:.3f}" for w in mean_w)
            + (f"; overrides {overrides}" if label != "bundle" else ""),
            flush=True,
        )
    if a.out is not None:
        atomic_write_json(a.out, {"args": {k2: str(v) for k2, v in vars(a).items()}, **result})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
