"""K-means planner before / after, side by side in one run: decision time and sum rate.

    python bench/kmeans.py                     # timing 4/500 + 16/5000, quality on paper walks
    python bench/kmeans.py --walks 2 --instants 100 --large-instants 20   # quicker

"before" is the hand-written implementation of base-939a427 (Lloyd's K-means with k-means++,
8 restarts, and a hand-written Hungarian assignment), kept verbatim below. "after" are the
planners: `kmeans` (scikit-learn `KMeans`, k-means++, 8 full restarts, fixed `random_state`;
`scipy.optimize.linear_sum_assignment`), `kmeans:4` (4 restarts) and `kmeans-fast`
(`kmeans_screened`: 8 k-means++ seedings screened by 5 of scikit-learn's Lloyd iterations, the
best 2 converge). Ratios are against "before" and against `kmeans`.

Timing: one `plan()` per instant (clustering + min-travel assignment) on the UE snapshots of
`scenarios/paper.toml` (4 UAVs / 500 UEs) and `scenarios/large.toml` (16 / 5000); median and
p95 ms, first instant dropped (imports, caches). Quality: mean sum rate (scenario fading) of
both planners over full-horizon walks with held-out seeds, the same walk and channel for both
(`uavctl.evaluation.run_planner`), and the mean K-means inertia of the two clusterings.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from typing import Any

import numpy as np

HELD_OUT_SEEDS = (9101, 9102, 9103, 9104, 9105, 9106, 9107, 9108)
AFTER_SPECS = ("kmeans", "kmeans:4", "kmeans-fast")  # 8 and 4 full restarts; screened restarts


# ---------------------------------------------------------------------------------------------
# "before": base-939a427 uavctl/planners/simple.py (kmeans, KMeansPlanner.plan) and
# uavctl/planners/exhaustive.py (assign_min_travel), unchanged but for names
def old_kmeans(
    points: np.ndarray, k: int, rng: np.random.Generator, restarts: int = 8, max_iter: int = 100
) -> np.ndarray:
    n = len(points)
    if n == 0:
        raise ValueError("k-means needs at least one point")
    best_centres = None
    best_inertia = np.inf
    for _ in range(restarts):
        centres = np.empty((k, points.shape[1]))
        centres[0] = points[rng.integers(n)]
        d2 = np.sum((points - centres[0]) ** 2, axis=1)
        for c in range(1, k):
            total = d2.sum()
            idx = rng.choice(n, p=d2 / total) if total > 0 else rng.integers(n)
            centres[c] = points[idx]
            d2 = np.minimum(d2, np.sum((points - centres[c]) ** 2, axis=1))
        for _ in range(max_iter):
            dist = np.sum((points[:, None, :] - centres[None]) ** 2, axis=2)
            label = np.argmin(dist, axis=1)
            new = centres.copy()
            for c in range(k):
                members = points[label == c]
                if len(members):
                    new[c] = members.mean(axis=0)
            if np.allclose(new, centres):
                centres = new
                break
            centres = new
        inertia = float(np.min(np.sum((points[:, None, :] - centres[None]) ** 2, axis=2), 1).sum())
        if inertia < best_inertia:
            best_inertia, best_centres = inertia, centres
    assert best_centres is not None
    return best_centres


def old_assign_min_travel(current_xy_m: np.ndarray, targets_xy_m: np.ndarray) -> np.ndarray:
    cur = np.asarray(current_xy_m, dtype=np.float64)[:, :2]
    tgt = np.asarray(targets_xy_m, dtype=np.float64)[:, :2]
    n = len(cur)
    cost = np.linalg.norm(cur[:, None, :] - tgt[None, :, :], axis=2)
    u = np.zeros(n + 1)
    v = np.zeros(n + 1)
    match = np.zeros(n + 1, dtype=np.intp)
    way = np.zeros(n + 1, dtype=np.intp)
    for i in range(1, n + 1):
        match[0] = i
        j0 = 0
        minv = np.full(n + 1, np.inf)
        used = np.zeros(n + 1, dtype=bool)
        while True:
            used[j0] = True
            i0 = match[j0]
            delta, j1 = math.inf, 0
            for j in range(1, n + 1):
                if not used[j]:
                    reduced = cost[i0 - 1, j - 1] - u[i0] - v[j]
                    if reduced < minv[j]:
                        minv[j], way[j] = reduced, j0
                    if minv[j] < delta:
                        delta, j1 = minv[j], j
            for j in range(n + 1):
                if used[j]:
                    u[match[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if match[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            match[j0] = match[j1]
            j0 = j1
    perm = np.empty(n, dtype=np.intp)
    for j in range(1, n + 1):
        perm[match[j] - 1] = j - 1
    return perm


def make_old_planner(context: Any) -> Any:
    from uavctl.planners.base import Planner

    class OldKMeansPlanner(Planner):
        name = "kmeans-before"

        def plan(self, ue_xy_m: Any, uav_xy_m: Any, instant: int) -> Any:
            rng = np.random.default_rng([0, instant, 0x4B4D])
            centres = old_kmeans(np.asarray(ue_xy_m, float), self.context.n_uavs, rng, 8)
            targets = self.context.clamp_to_area(centres)
            return targets[old_assign_min_travel(np.asarray(uav_xy_m, float), targets)]

    return OldKMeansPlanner(context)


# ---------------------------------------------------------------------------------------------


def inertia(points: np.ndarray, centres: np.ndarray) -> float:
    return float(np.min(np.sum((points[:, None, :] - centres[None]) ** 2, axis=2), 1).sum())


def time_plans(planner: Any, ue: np.ndarray, uav0: np.ndarray) -> tuple[float, float, float, float]:
    """(median wall ms, p95 wall ms, median CPU ms, mean inertia m²) of plan() (first dropped).

    CPU time (this process, all its threads) is what a call costs; on a shared, oversubscribed
    machine the wall time also counts the time the process waited for a core.
    """
    planner.reset(uav0)
    uav = uav0.copy()
    wall, cpu, inertias = [], [], []
    for t in range(len(ue)):
        start, start_cpu = time.perf_counter(), time.process_time()
        uav = np.asarray(planner.plan(ue[t], uav, t), dtype=np.float64)
        cpu.append((time.process_time() - start_cpu) * 1e3)
        wall.append((time.perf_counter() - start) * 1e3)
        inertias.append(inertia(ue[t], uav))
    wall, cpu = wall[1:], cpu[1:]
    return (
        statistics.median(wall),
        float(np.percentile(wall, 95)),
        statistics.median(cpu),
        float(np.mean(inertias)),
    )


def timing(scenario_path: str, n_instants: int) -> None:
    from uavctl.planners import make_planner, planning_context
    from uavctl.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    context = planning_context(scenario)
    ue = scenario.ue_trajectory(n_instants + 1, HELD_OUT_SEEDS[0])
    uav0 = np.random.default_rng(0).uniform(0, scenario.width_m, (scenario.n_uavs, 2))
    before = time_plans(make_old_planner(context), ue, uav0)
    print(f"{scenario.name}: {scenario.n_uavs} UAVs / {ue.shape[1]} UEs, {n_instants} instants")
    rows = [("before", before)]
    for spec in AFTER_SPECS:
        rows.append((spec, time_plans(make_planner(spec, context, scenario), ue, uav0)))
    for label, r in rows:
        print(
            f"  {label:<11} wall median {r[0]:8.2f} ms  p95 {r[1]:8.2f} ms  "
            f"CPU median {r[2]:8.2f} ms  inertia {r[3]:.6g} m²"
        )
    for ref_label, ref in rows[:2]:  # against before and against kmeans
        for label, r in rows[1:]:
            if label == ref_label:
                continue
            print(
                f"  {ref_label} / {label}: wall {ref[0] / r[0]:.2f}×, CPU {ref[2] / r[2]:.2f}× "
                f"faster; inertia {label} / {ref_label} {r[3] / ref[3]:.5f}"
            )


def quality(scenario_path: str, n_walks: int, n_instants: int | None) -> None:
    from uavctl.evaluation import run_planner
    from uavctl.planners import initial_uav_positions, make_planner, planning_context
    from uavctl.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    context = planning_context(scenario)
    n_t = n_instants or scenario.instants
    print(f"{scenario.name}: mean sum rate of the K-means planner, {n_t} instants per walk")
    if n_walks < 1:
        return
    labels = AFTER_SPECS
    ratios: dict[str, list[float]] = {label: [] for label in labels}
    for seed in HELD_OUT_SEEDS[:n_walks]:
        trajectory = scenario.ue_trajectory(n_t, seed)
        initial = initial_uav_positions(context, trajectory[0])
        planners = [make_old_planner(context)]
        planners += [make_planner(spec, context, scenario) for spec in AFTER_SPECS]
        means = []
        for planner in planners:
            trace = run_planner(
                "kmeans", scenario, context, trajectory, initial, seed, planner=planner
            )
            means.append(trace.mean_sum_rate_bps)
        line = f"  walk seed {seed}: before {means[0] / 1e6:9.3f} Mbit/s"
        for label, mean in zip(labels, means[1:], strict=True):
            ratios[label].append(mean / means[0])
            line += f"  {label} {mean / 1e6:9.3f} ({mean / means[0]:.5f})"
        print(line)
        sk = means[1]
        print("    / kmeans: " + "  ".join(
            f"{label} {mean / sk:.5f}" for label, mean in zip(labels[1:], means[2:], strict=True)
        ))  # fmt: skip
    for label, r in ratios.items():
        print(
            f"  over {len(r)} walks: {label} / before mean {np.mean(r):.5f}, "
            f"min {np.min(r):.5f}, max {np.max(r):.5f}"
        )
    base = np.array(ratios["kmeans"])
    for label in AFTER_SPECS[1:]:
        r = np.array(ratios[label]) / base
        print(f"  over {len(r)} walks: {label} / kmeans mean {r.mean():.5f}, min {r.min():.5f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timing-instants", type=int, default=30, help="(default: %(default)s)")
    parser.add_argument("--walks", type=int, default=5, help="held-out walks (default: 5)")
    parser.add_argument(
        "--instants", type=int, default=None, help="per paper walk (default: the scenario's T)"
    )
    parser.add_argument(
        "--large-walks", type=int, default=1, help="walks of large.toml (default: %(default)s)"
    )
    parser.add_argument(
        "--large-instants", type=int, default=50, help="per large walk (default: %(default)s)"
    )
    args = parser.parse_args()
    import os

    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    timing("scenarios/paper.toml", args.timing_instants)
    timing("scenarios/large.toml", args.timing_instants)
    quality("scenarios/paper.toml", args.walks, args.instants)
    if args.large_walks:
        quality("scenarios/large.toml", args.large_walks, args.large_instants)
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
