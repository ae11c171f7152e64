"""The route oracle's starts solved one after another against in parallel processes.

`solve_cached(…, jobs=N)` solves the default start and the anchored starts (every 100 instants:
four more at T = 500) in up to N processes. This solves the same walk with `jobs=1` and with
`jobs=N`, nothing cached, alternating the order on each repeat (the machine is shared and
noisy), checks the routes are identical and prints the wall-time ratio.

    python bench/oracle_jobs.py --scenario scenarios/paper.toml --seed 1 --instants 500 --jobs 2
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from uavctl.io import atomic_write_json
from uavctl.planners import planning_context
from uavctl.planners.route_oracle import available_cores, oracle_for, solve_cached
from uavctl.scenario import load_scenario
from uavctl.train.reference import initial_positions


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="scenarios/paper.toml")
    ap.add_argument("--seed", type=int, default=1, help="walk seed (default: 1)")
    ap.add_argument("--instants", type=int, default=500, help="horizon T (default: 500)")
    ap.add_argument("--jobs", type=int, default=available_cores(), help="parallel processes")
    ap.add_argument("--repeats", type=int, default=1, help="pairs of runs (default: 1)")
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON")
    a = ap.parse_args(argv)
    if a.out is not None and a.out.exists():
        ap.error(f"--out {a.out} exists; pick a new path (results are never overwritten)")
    scenario = load_scenario(a.scenario)
    ctx = planning_context(scenario)
    oracle = oracle_for(ctx)
    walk = np.asarray(scenario.ue_trajectory(a.instants, a.seed), dtype=np.float64)
    initial = initial_positions(scenario)
    starts = 1 + len(oracle.anchors(a.instants))
    print(
        f"{a.scenario} walk {a.seed}, T = {a.instants}: {starts} starts, jobs 1 against "
        f"{a.jobs} ({available_cores()} cores)",
        flush=True,
    )
    wall: dict[int, list[float]] = {1: [], a.jobs: []}
    routes: dict[int, np.ndarray] = {}
    for r in range(a.repeats):
        for jobs in (1, a.jobs) if r % 2 == 0 else (a.jobs, 1):
            t0 = time.perf_counter()
            sol = solve_cached(oracle, [walk], initial, None, jobs=jobs)
            wall[jobs].append(time.perf_counter() - t0)
            print(
                f"  repeat {r + 1}, jobs {jobs}: {wall[jobs][-1]:.1f} s wall, "
                f"objective {sol.objective_bps / 1e6:.3f} Mbit/s ({sol.start_name})",
                flush=True,
            )
            if jobs in routes and not np.array_equal(routes[jobs], sol.route_xy_m):
                print("  the same setting gave a different route", file=sys.stderr)
                return 1
            routes[jobs] = sol.route_xy_m
    same = bool(np.array_equal(routes[1], routes[a.jobs]))
    serial, parallel = float(np.median(wall[1])), float(np.median(wall[a.jobs]))
    print(f"median wall: jobs 1 {serial:.1f} s, jobs {a.jobs} {parallel:.1f} s")
    print(f"speed-up {serial / parallel:.2f}x; identical routes: {same}")
    if a.out is not None:
        atomic_write_json(
            a.out,
            {"scenario": a.scenario, "seed": a.seed, "instants": a.instants, "starts": starts,
             "jobs": a.jobs, "cores": available_cores(), "wall_s": {str(k): v for k, v in
             wall.items()}, "speedup": serial / parallel, "identical_routes": same},
        )  # fmt: skip
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
