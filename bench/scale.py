"""Scale-out benchmarks (docs/scale.md): Ray workers, torch vs numpy, local-search gap.

    python bench/scale.py workers [--instants 24]   # eval wall time, 1 vs 2 Ray workers
    python bench/scale.py torch                     # batched evaluator: torch CPU vs numpy
    python bench/scale.py gap [--instants 6]        # local search vs the exact optimum

Timings on a shared machine are noisy: each pair is measured side by side, ratios reported.
Prints one JSON line per measurement.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def bench_workers(instants: int, scenario_path: str) -> None:
    from uavctl.distributed import init_ray, run_evaluation_distributed
    from uavctl.evaluation import run_evaluation
    from uavctl.scenario import load_scenario

    scenario = load_scenario(ROOT / scenario_path)
    specs = ["exhaustive", "kmeans"]
    init_ray(num_cpus=2)
    run_evaluation_distributed(scenario, ["kmeans"], instants=2, workers=2)  # warm the workers
    walls = {}
    for workers in (1, 2, 1, 2):  # interleaved: load drifts on a shared machine
        start = time.perf_counter()
        run_evaluation_distributed(scenario, specs, instants=instants, workers=workers)
        walls.setdefault(workers, []).append(time.perf_counter() - start)
    start = time.perf_counter()
    run_evaluation(scenario, specs, instants=instants, progress=False)
    serial_s = time.perf_counter() - start
    w1, w2 = min(walls[1]), min(walls[2])
    print(json.dumps({
        "bench": "eval_workers", "scenario": scenario.name, "instants": instants,
        "planners": specs, "wall_s_1_worker": w1, "wall_s_2_workers": w2,
        "speedup_2_over_1": w1 / w2, "wall_s_serial_no_ray": serial_s,
    }))  # fmt: skip


def bench_torch(repeats: int = 3) -> None:
    import torch

    from uavctl.netmodel import torch_eval
    from uavctl.netmodel.network import CandidateScorer, sum_rate_batch
    from uavctl.planners import planning_context
    from uavctl.scenario import load_scenario

    torch.set_num_threads(1)  # one core each, like the numpy path
    s = load_scenario(ROOT / "scenarios/paper.toml")
    ctx = planning_context(s)
    ue = s.ue_trajectory(2)[1]
    rng = np.random.default_rng(0)
    batch = rng.uniform(0, 5000, (2048, 4, 2))
    scorer = CandidateScorer(ctx.network, ue, ctx.grid_candidates_xy_m())
    tscorer = torch_eval.TorchCandidateScorer(scorer, device="cpu")
    rows = rng.integers(0, 100, (65536, 4))
    cases = {
        "sum_rate_batch_2048": (
            lambda: sum_rate_batch(ctx.network, ue, batch),
            lambda: torch_eval.sum_rate_batch(ctx.network, ue, batch, device="cpu"),
        ),
        "candidate_score_65536": (
            lambda: scorer._score_numpy(rows),
            lambda: tscorer.score(rows),
        ),
    }
    for name, (f_np, f_t) in cases.items():
        f_np(), f_t()
        t_np, t_t = [], []
        for _ in range(repeats):
            a = time.perf_counter()
            f_np()
            b = time.perf_counter()
            f_t()
            t_np.append(b - a)
            t_t.append(time.perf_counter() - b)
        print(json.dumps({
            "bench": "torch_vs_numpy", "case": name, "numpy_s": min(t_np),
            "torch_cpu_f64_s": min(t_t), "torch_over_numpy": min(t_t) / min(t_np),
            "cuda": torch.cuda.is_available(),
        }))  # fmt: skip


def bench_gap(instants: int) -> None:
    """Local search (greedy + K-means starts, coordinate sweeps) vs the exact optimum."""
    from uavctl.netmodel.network import CandidateScorer
    from uavctl.planners import planning_context
    from uavctl.planners.exhaustive import best_combination, best_local_search
    from uavctl.scenario import load_scenario

    s = load_scenario(ROOT / "scenarios/paper.toml")
    ctx = planning_context(s)
    traj = s.ue_trajectory(s.instants)
    picks = np.linspace(0, s.instants - 1, instants).round().astype(int)
    for m, g in ((3, 8), (3, 10), (4, 8), (4, 10)):
        cand = ctx.grid_candidates_xy_m(g)
        ratios, exact_s, local_s = [], 0.0, 0.0
        for t in picks:
            scorer = CandidateScorer(ctx.network, traj[t], cand)
            a = time.perf_counter()
            _, best = best_combination(scorer, m)
            b = time.perf_counter()
            idx = best_local_search(scorer, m, traj[t], seed=int(t))
            local_s += time.perf_counter() - b
            exact_s += b - a
            ratios.append(float(scorer.score(idx[None])[0]) / best)
        print(json.dumps({
            "bench": "local_search_gap", "M": m, "G": g, "instants": len(picks),
            "ratio_mean": float(np.mean(ratios)), "ratio_min": float(np.min(ratios)),
            "optimal_share": float(np.mean(np.isclose(ratios, 1.0, rtol=1e-9))),
            "exact_s_per_instant": exact_s / len(picks),
            "local_s_per_instant": local_s / len(picks),
        }))  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("workers", "torch", "gap", "all"))
    p.add_argument("--instants", type=int, default=None)
    p.add_argument("--scenario", default="scenarios/paper.toml")
    a = p.parse_args()
    if a.what in ("torch", "all"):
        bench_torch()
    if a.what in ("gap", "all"):
        bench_gap(a.instants or 6)
    if a.what in ("workers", "all"):
        bench_workers(a.instants or 24, a.scenario)
    return 0


if __name__ == "__main__":
    sys.exit(main())
