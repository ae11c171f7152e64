"""Decision time of a bundle with a UE forecast beside its source, measured side by side.

Both fly the same walk instant by instant (consecutive instants, so the forecast applies from
instant W on), alternating in rounds in one process so that the machine's load falls on both.
Prints the median and p99 per round and the ratio of the medians.

    python bench/forecast_latency.py --bundles policies/dqn-gain-guard policies/dqn-gain-lead
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from uavctl.planners import make_planner, planning_context
from uavctl.scenario import load_scenario


def one_round(planner: object, walk: np.ndarray, start: np.ndarray) -> list[float]:
    planner.reset(start)  # type: ignore[attr-defined]
    uav, times = start.copy(), []
    for t in range(len(walk)):
        t0 = time.perf_counter()
        uav = planner.plan(walk[t], uav, t)  # type: ignore[attr-defined]
        times.append(time.perf_counter() - t0)
    return times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bundles", nargs=2, required=True, metavar=("SOURCE", "FORECAST"))
    ap.add_argument("--scenario", default="scenarios/paper.toml")
    ap.add_argument("--instants", type=int, default=500)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args(argv)
    sc = load_scenario(a.scenario)
    ctx = planning_context(sc)
    planners = [make_planner(f"dqn:{b}", ctx, sc) for b in a.bundles]
    walk = sc.ue_trajectory(a.instants, 1)
    start = planners[0].bundle.initial_uav_xy_m  # type: ignore[attr-defined]
    medians: dict[str, list[float]] = {b: [] for b in a.bundles}
    for r in range(a.rounds):
        for b, p in zip(a.bundles, planners, strict=True):
            ms = 1e3 * np.asarray(one_round(p, walk, start))
            medians[b].append(float(np.median(ms)))
            print(f"round {r}: {b}: median {np.median(ms):.3f} ms, p99 {np.percentile(ms, 99):.3f}")
    src, fc = (float(np.median(medians[b])) for b in a.bundles)
    print(f"median of rounds: {src:.3f} / {fc:.3f} ms; forecast / source = {fc / src:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
