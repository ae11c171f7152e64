"""How much of a window's loss is where the UAVs stand when it begins (docs/dqn.md).

For each walk and 50-instant window [a, a + 50), the route oracle solves that window alone
(`RouteOracle.solve` on the UEs of instants a … a + 49) from several start positions:

- `grid@a`: the grid exhaustive's optimum at instant a (a mover that could be anywhere by then);
- `PLANNER`: where each `--planner` stands at instant a − 1 on that walk (its own trace).

Each window route is scored with the scenario's fading and divided by the grid exhaustive over
the same instants (its cached trace, every `--stride`-th instant), as `uavctl.train.evaluate`
does. A planner whose own window ratio is low while its start gives the window-alone DP little
more has lost the window before it began.

    python bench/oracle_window.py --seeds 1 --windows 100 --stride 1 --count-in 0,0,2500,2500 \
        --planner dqn:policies/dqn-gain-guard --planner route-oracle:2,0 --planner route-oracle
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from uavctl.evaluation import score_positions
from uavctl.planners import PlanningContext, planning_context
from uavctl.planners.reference_trace import exhaustive_trace
from uavctl.planners.route_oracle import RouteOracle
from uavctl.resources import cache_dir
from uavctl.scenario import Scenario, load_scenario
from uavctl.train.evaluate import build_planner, run_trace
from uavctl.train.reference import initial_positions

WINDOW = 50


def window_ratio(
    ctx: PlanningContext,
    scenario: Scenario,
    walk: np.ndarray,
    seed: int,
    route: np.ndarray,
    a: int,
    taken: list[int],
    ref_bps: float,
) -> float:
    """Faded sum rate of `route` (row 0 = instant a) on the instants taken, / the reference."""
    rates = [
        score_positions(ctx.network, walk[t], route[t - a], t, seed, scenario.fading)[0]
        for t in taken
    ]
    return float(np.mean(rates)) / ref_bps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="scenarios/paper.toml")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--windows", default="100", help="window starts, comma-separated")
    ap.add_argument("--stride", type=int, default=5, help="the exhaustive's stride (cached)")
    ap.add_argument("--planner", action="append", default=[], dest="planners")
    ap.add_argument("--out", type=Path, help="write the ratios here (JSON)")
    ap.add_argument(
        "--count-in",
        metavar="X0,Y0,X1,Y1",
        help="also print, per planner, how many UAVs are inside this rectangle (m) at every "
        "25th instant (e.g. the paper's Section 1: 0,0,2500,2500)",
    )
    args = ap.parse_args(argv)
    scenario = load_scenario(args.scenario)
    ctx = planning_context(scenario)
    oracle = RouteOracle(ctx.network, ctx.area_width_m, ctx.area_height_m, ctx.step_m)
    starts_at = [int(a) for a in args.windows.split(",")]
    n_t = scenario.instants
    for a in starts_at:
        if not 0 < a <= n_t - WINDOW:
            ap.error(f"--windows: {a} is not in [1, {n_t - WINDOW}]")
    box = [float(v) for v in args.count_in.split(",")] if args.count_in else None
    rows: list[dict[str, object]] = []
    for seed in args.seeds:
        walk = scenario.ue_trajectory(n_t, seed)
        exh = exhaustive_trace(scenario, seed, seed, n_t, cache_dir(), stride=args.stride)
        grid_at = dict(zip(exh.instants.tolist(), exh.uav_xy_m, strict=True))
        ref_at = dict(zip(exh.instants.tolist(), exh.sum_rate_bps, strict=True))
        traces = {}
        for spec in args.planners:
            planner = build_planner(spec, ctx, scenario)
            traces[spec] = run_trace(planner, scenario, walk, initial_positions(scenario), seed)
            if box is not None:
                x0, y0, x1, y1 = box
                xy = traces[spec]["uav_xy_m"][::25]
                inside = ((xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0)
                          & (xy[..., 1] <= y1)).sum(axis=1)  # fmt: skip
                print(
                    f"walk {seed} {spec}: UAVs inside at instants 0, 25, 50, …: "
                    + " ".join(str(int(n)) for n in inside),
                    flush=True,
                )
        taken_at = {a: [t for t in range(a, a + WINDOW) if t in ref_at] for a in starts_at}
        ref_of = {a: float(np.mean([ref_at[t] for t in taken_at[a]])) for a in starts_at}
        for a in starts_at:
            starts = {f"grid@{a}": np.asarray(grid_at[a - a % args.stride])}
            for spec, trace in traces.items():
                starts[spec] = trace["uav_xy_m"][a - 1]
            for name, start in starts.items():
                window = oracle.solve([walk[a : a + WINDOW]], np.asarray(start)).route_xy_m
                row: dict[str, object] = {
                    "walk": seed,
                    "window": a,
                    "start": name,
                    "window_alone_from_start": window_ratio(
                        ctx, scenario, walk, seed, window, a, taken_at[a], ref_of[a]
                    ),
                }
                if name in traces:  # the planner's own trace over the window, for comparison
                    row["planner_itself"] = window_ratio(
                        ctx, scenario, walk, seed, traces[name]["uav_xy_m"][a:], a,
                        taken_at[a], ref_of[a],
                    )  # fmt: skip
                rows.append(row)
                own = row.get("planner_itself")
                print(
                    f"walk {seed} window {a}-{a + WINDOW} start {name:32s} window alone "
                    f"{row['window_alone_from_start']:.3f}"
                    + ("" if own is None else f"   the planner itself {own:.3f}"),
                    flush=True,
                )
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
