"""Decision time of the fleet-agnostic policy (one batched forward pass for the whole fleet),
side by side with K-means, in one run, on real scenario snapshots.

    python bench/fleet_policy.py                                   # huge (64 UAVs, 20 000 UEs)
    python bench/fleet_policy.py --scenario scenarios/large.toml --policy policies/dqn-fleet
    python bench/fleet_policy.py --scenario scenarios/large.toml --also policies/dqn-fleet-guard

One decision = what the `dqn:` planner does per instant: encode the `ego-set` observation of
every UAV (summed-area density patches, nearest-neighbour slots) and pick each UAV's greedy move,
through the numpy path (the controller's) and the torch path (`device`: auto = CUDA when
present). Target (issue 13): ≤ 5 ms per decision for 64 UAVs / 20 000 UEs on the CPU.
Prints medians and p95 over `--instants` instants of the scenario's walk and the ratio of
K-means to the policy. `--also POLICY` times another bundle's `dqn:` decisions in the same
run (e.g. `dqn-fleet-guard`, whose encoding scores every UAV's five moves). `--gains` times
those move gains apart: the candidates' link tables, then the gains by the fleet's two nearest
UAVs per UE (`MoveScorer.rates_alone`) and UAV by UAV (`rates(j, stay)`, what they replaced),
alternating, with the largest relative difference between the two.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _times(fn, repeats: int) -> tuple[np.ndarray, np.ndarray]:
    """(wall, CPU) ms per call. The process's CPU time is what the work costs on one core; the
    wall time adds whatever else the machine runs (on a shared machine the two differ)."""
    wall, cpu = np.empty(repeats), np.empty(repeats)
    for i in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn(i)
        wall[i] = time.perf_counter() - start
        cpu[i] = time.process_time() - start_cpu
    return wall * 1e3, cpu * 1e3


def _gain_rows(scenario, walk, uav, n: int) -> list:
    """Link tables, then the move gains by two nearest UAVs and UAV by UAV, alternating."""
    from uavctl.netmodel.mobility import MOVES, STAY
    from uavctl.netmodel.network import MoveScorer

    net = scenario.network()
    stay = STAY
    area = (scenario.width_m, scenario.height_m)
    k = max(3, n // 5)
    tables, fast, slow = np.empty(k), np.empty(k), np.empty(k)
    worst = 0.0
    for i in range(k):
        start = time.perf_counter()
        scorer = MoveScorer(net, walk[i], uav, MOVES * scenario.uav_step_m, area)
        tables[i] = time.perf_counter() - start
        start = time.perf_counter()
        a = scorer.rates_alone(stay)
        fast[i] = time.perf_counter() - start
        start = time.perf_counter()
        b = np.stack([scorer.rates(j, np.full(len(uav), stay)) for j in range(len(uav))])
        slow[i] = time.perf_counter() - start
        worst = max(worst, float(np.max(np.abs(a / b - 1.0))))
    print(f"  move gains, two nearest vs UAV by UAV: largest relative difference {worst:.1e}")
    cpu = np.full(k, np.nan)  # wall only here
    return [
        ("gains: link tables", (tables * 1e3, cpu)),
        ("gains: two nearest UAVs", (fast * 1e3, cpu)),
        ("gains: UAV by UAV", (slow * 1e3, cpu)),
    ]


def main(argv: list[str] | None = None) -> int:
    from uavctl.planners import make_planner, planning_context
    from uavctl.policy import load_bundle
    from uavctl.scenario import load_scenario

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenario", default="scenarios/huge.toml")
    parser.add_argument("--policy", default="policies/dqn-fleet")
    parser.add_argument("--instants", type=int, default=50, help="snapshots timed (walk 1)")
    parser.add_argument("--device", default="auto", help="torch path device (auto: CUDA if any)")
    parser.add_argument("--no-kmeans", action="store_true", help="skip the K-means baseline")
    parser.add_argument(
        "--also", action="append", default=[], metavar="POLICY", help="another bundle's decisions"
    )
    parser.add_argument("--gains", action="store_true", help="time the move gains apart")
    ns = parser.parse_args(argv)

    scenario = load_scenario(ns.scenario)
    context = planning_context(scenario)
    n = ns.instants
    walk = scenario.ue_trajectory(n, 1)
    uav = scenario.launch_xy_m
    bundle = load_bundle(
        ns.policy,
        scenario.n_uavs,
        n_ues=scenario.n_ues,
        area_m=(scenario.width_m, scenario.height_m),
    )
    planner = make_planner(f"dqn:{ns.policy}", context, scenario)
    torch_policy = bundle.torch_policy(ns.device)

    rows = []

    # the planner's own encoding: with a budgeted filter, the gains only where they are scored
    def encode(t: int) -> np.ndarray:
        return planner.observation(uav, walk[t], t)

    rows.append(("encode (numpy)", _times(encode, n)))
    obs = encode(0)
    rows.append(("forward (numpy)", _times(lambda t: bundle.act(obs), n)))
    rows.append(
        (f"forward (torch {torch_policy.device})", _times(lambda t: torch_policy.act(obs), n))
    )
    rows.append(("decision dqn: planner", _times(lambda t: planner.plan(walk[t], uav, t), n)))
    rows.append(
        (
            f"decision torch {torch_policy.device}",
            _times(lambda t: torch_policy.act(encode(t)), n),
        )
    )
    for other in ns.also:
        also = make_planner(f"dqn:{other}", context, scenario)
        plan = also.plan
        rows.append((f"decision dqn:{other}", _times(lambda t, p=plan: p(walk[t], uav, t), n)))
    if ns.gains:
        rows += _gain_rows(scenario, walk, uav, n)
    if not ns.no_kmeans:
        kmeans = make_planner("kmeans", context, scenario)
        kmeans.reset(uav)
        k = max(3, n // 10)  # K-means is slow at this size: fewer instants
        rows.append(("decision kmeans", _times(lambda t: kmeans.plan(walk[t], uav, t), k)))
    print(
        f"{scenario.name}: {scenario.n_uavs} UAVs, {scenario.n_ues} UEs, "
        f"{scenario.width_m:g}×{scenario.height_m:g} m; policy {ns.policy}"
    )
    print(f"  {'':>28}  wall median      p95    CPU median (ms)")
    for name, (wall, cpu) in rows:
        print(
            f"  {name:>28}: {np.median(wall):9.3f} {np.percentile(wall, 95):9.3f}"
            f" {np.median(cpu):9.3f}"
        )
    wall, cpu = (float(np.median(x)) for x in rows[3][1])
    if not ns.no_kmeans:
        ratio = float(np.median(rows[-1][1][0])) / wall
        print(f"  kmeans / dqn-fleet decision wall time: {ratio:.1f}×")
    verdict = "met" if wall <= 5.0 else "NOT met"
    print(f"  target ≤ 5 ms per decision: {verdict} (wall {wall:.2f} ms, CPU {cpu:.2f} ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
