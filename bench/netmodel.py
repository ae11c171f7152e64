"""Benchmark of the batched evaluator and the exhaustive planner; prints small tables.

    python bench/netmodel.py [--repeats 3] [--skip-numpy] [--cold-jit]
    python bench/netmodel.py --compare REV [--repeat 3]

Everything is measured side by side in one run (the machine is shared, so read the ratios).
Scenario: a stand-in for scenarios/paper.toml: 5000 m × 5000 m, one GBS at the centre, 500 UEs,
4 UAVs at 200 m, the paper's radio defaults (`RadioConfig()`), mean channel.

``--compare REV`` measures the throughput of every evaluator path, one exhaustive decision and
the training environment (`BatchedMovementEnv`, 8 episodes of scenarios/paper.toml, agent-steps/s)
for the package as committed at git revision REV (exported to a temporary folder) and for the
working tree, alternating old and new child processes so that both see the same machine load,
and prints new/old per path (> 1: the working tree is faster). Rates there are per CPU second.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

# a `--compare` worker measures the exported old tree named by UAVCTL_BENCH_TREE
sys.path.insert(0, os.environ.get("UAVCTL_BENCH_TREE") or str(Path(__file__).resolve().parents[1]))

from uavctl.netmodel import _kernels
from uavctl.netmodel.network import (
    CandidateScorer,
    Network,
    RadioConfig,
    sum_rate,
    sum_rate_batch,
)
from uavctl.planners.exhaustive import best_combination, local_search
from uavctl.planners.simple import kmeans

_REPO = Path(__file__).resolve().parents[1]
AREA_M = 5000.0
N_UE = 500
N_UAV = 4
GRID = 10


def paper_network() -> Network:
    return Network(RadioConfig(), np.array([[AREA_M / 2, AREA_M / 2]]), uav_height_m=200.0)


def snapshots(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    n_in = int(0.9 * N_UE)
    return {
        "uniform": rng.uniform(0.0, AREA_M, (N_UE, 2)),
        # mid-window of the paper's schedule: 90 % of the UEs in Section 1 (0..2500 m)²
        "90% in Section 1": np.concatenate(
            [rng.uniform(0.0, AREA_M / 2, (n_in, 2)), rng.uniform(0.0, AREA_M, (N_UE - n_in, 2))]
        ),
    }


def grid_candidates(g: int = GRID) -> np.ndarray:
    c = (np.arange(g) + 0.5) * AREA_M / g
    gx, gy = np.meshgrid(c, c, indexing="xy")
    return np.stack([gx.ravel(), gy.ravel()], axis=-1)


def rate_per_s(
    fn: Callable[[], object],
    n_items: int,
    min_s: float = 0.5,
    clock: Callable[[], float] = time.perf_counter,
) -> float:
    """Items per second of fn() (repeats until min_s of `clock` has passed)."""
    calls, start = 0, clock()
    while True:
        fn()
        calls += 1
        elapsed = clock() - start
        if elapsed >= min_s:
            return calls * n_items / elapsed


def table(title: str, header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print(f"\n{title}")
    print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))


def cold_jit_seconds() -> float:
    """CPU seconds to compile both kernels in a fresh process with an empty numba cache."""
    code = (
        "import time, numpy as np\n"
        "from uavctl.netmodel.network import CandidateScorer, Network, RadioConfig\n"
        "from uavctl.planners.exhaustive import best_combination\n"
        "net = Network(RadioConfig(), np.array([[0.0, 0.0]]))\n"
        "sc = CandidateScorer(net, np.random.rand(20, 2) * 1e3, np.random.rand(8, 2) * 1e3)\n"
        "t = time.process_time(); best_combination(sc, 4)\n"
        "print(time.process_time() - t)\n"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        root = str(Path(__file__).resolve().parents[1])
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True
        )
    return float(out.stdout.strip().splitlines()[-1])


def env_agent_steps_per_s(
    min_s: float = 2.0, clock: Callable[[], float] = time.process_time
) -> float:
    """Training-environment throughput: 8 episodes of the paper scenario, random moves (steps)."""
    from uavctl.policy.observation import ObservationSpec
    from uavctl.scenario import load_scenario
    from uavctl.train.env import BatchedMovementEnv

    sc = load_scenario("scenarios/paper.toml")
    spec = ObservationSpec.for_scenario("xy", 1, sc, 8)
    init = np.array([[1250.0, 1250.0], [3750.0, 1250.0], [1250.0, 3750.0], [3750.0, 3750.0]])
    env = BatchedMovementEnv(sc, 8, spec, init[: sc.n_uavs])
    env.reset(list(range(11, 19)))
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 5, (1000, 8, sc.n_uavs))
    steps, elapsed = 0, 0.0
    while elapsed < min_s:
        start = clock()
        env.step(actions[steps % len(actions)])
        elapsed += clock() - start  # steps only: a reset (the UE walk) is not the env's physics
        steps += 1
        if env.t >= env.instants:
            env.reset(list(range(11, 19)))
    return steps * 8 * sc.n_uavs / elapsed


def measure_paths() -> dict[str, float]:
    """One side of ``--compare``: items per CPU second of each path in the tree being imported.

    CPU time (all threads of this process), not wall time: on a shared machine the wall clock
    mostly measures the neighbours; CPU time per item is what a change to the code moves.
    """
    cpu = time.process_time
    from uavctl.netmodel import torch_eval

    net = paper_network()
    cand = grid_candidates()
    ue = snapshots()["uniform"]
    rng = np.random.default_rng(1)
    configs = np.array([rng.choice(len(cand), N_UAV, replace=False) for _ in range(20000)])
    xy = cand[configs]
    scorer = CandidateScorer(net, ue, cand)
    scorer.score(configs[:10])  # JIT cache load outside the clock
    best_combination(CandidateScorer(net, ue[:20], cand[:8]), N_UAV)
    out = {
        "sum_rate per configuration (loop)": rate_per_s(
            lambda: [sum_rate(net, ue, xy[k]) for k in range(200)], 200, clock=cpu
        ),
        "sum_rate_batch (exact, chunked)": rate_per_s(
            lambda: sum_rate_batch(net, ue, xy[:2000]), 2000, clock=cpu
        ),
        "torch_eval.sum_rate_batch (CPU, float64)": rate_per_s(
            lambda: torch_eval.sum_rate_batch(net, ue, xy[:4000], device="cpu"), 4000, clock=cpu
        ),
        "CandidateScorer construction (500 UEs × 100)": rate_per_s(
            lambda: CandidateScorer(net, ue, cand), 1, clock=cpu
        ),
        "CandidateScorer numpy path": rate_per_s(
            lambda: scorer._score_numpy(configs), 20000, clock=cpu
        ),
    }
    if _kernels.HAVE_NUMBA:
        big = np.tile(configs, (10, 1))
        out["CandidateScorer numba (score)"] = rate_per_s(
            lambda: scorer.score(big), len(big), clock=cpu
        )
        ue90 = snapshots()["90% in Section 1"]
        out["exhaustive decision, numba B&B (decisions/s)"] = rate_per_s(
            lambda: best_combination(CandidateScorer(net, ue90, cand), N_UAV, backend="numba"),
            1,
            clock=cpu,
        )
    out["training env BatchedMovementEnv (agent-steps/s)"] = env_agent_steps_per_s()
    return out


def _export(rev: str, into: str) -> None:
    archive = os.path.join(into, "old.tar")
    subprocess.run(
        ["git", "-C", str(_REPO), "archive", "-o", archive, rev, "uavctl", "scenarios"], check=True
    )
    with tarfile.open(archive) as tar:
        tar.extractall(into, filter="data")


def _child(tree: str) -> dict[str, float]:
    env = dict(os.environ, UAVCTL_BENCH_TREE=tree, PYTHONPATH=tree)
    out = subprocess.run(
        [sys.executable, os.path.abspath(__file__), "--worker"],
        env=env,
        cwd=tree,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def compare(rev: str, repeat: int) -> None:
    with tempfile.TemporaryDirectory() as old_tree:
        _export(rev, old_tree)
        old: list[dict[str, float]] = []
        new: list[dict[str, float]] = []
        for _ in range(repeat):
            # interleaved, so a load change on the shared machine hits both sides alike
            old.append(_child(old_tree))
            new.append(_child(str(_REPO)))
    rows = []
    ratios = []
    for name in new[0]:
        o = statistics.median(r[name] for r in old)
        w = statistics.median(r[name] for r in new)
        ratios.append(w / o)
        rows.append([name, f"{o:,.1f}", f"{w:,.1f}", f"{w / o:.3f}"])
    table(
        f"old = {rev}, new = working tree; items/s, median of {repeat} alternating runs each",
        ["path", "old /s", "new /s", "new/old"],
        rows,
    )
    print(f"geometric mean new/old: {statistics.geometric_mean(ratios):.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="exhaustive runs per median")
    parser.add_argument("--skip-numpy", action="store_true", help="skip the slow numpy search")
    parser.add_argument("--cold-jit", action="store_true", help="also time a cold numba compile")
    parser.add_argument("--compare", metavar="REV", help="throughput at git REV vs the tree")
    parser.add_argument("--repeat", type=int, default=3, help="runs per side with --compare")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(measure_paths()))
        return
    if args.compare:
        compare(args.compare, args.repeat)
        return

    net = paper_network()
    cand = grid_candidates()
    snaps = snapshots()
    ue = snaps["uniform"]
    rng = np.random.default_rng(1)
    configs = np.array([rng.choice(len(cand), N_UAV, replace=False) for _ in range(20000)])
    print(
        f"numba: {'yes, ' + _kernels.numba.__version__ if _kernels.HAVE_NUMBA else 'no'}; "
        f"threads: {_kernels.numba.get_num_threads() if _kernels.HAVE_NUMBA else 1}; "
        f"{N_UE} UEs, {N_UAV} UAVs + 1 GBS, {GRID}×{GRID} grid"
    )

    # ---- JIT: first call loads the cache or compiles
    start = time.perf_counter()
    scorer = CandidateScorer(net, ue, cand)
    scorer.score(configs[:10])
    best_combination(CandidateScorer(net, ue[:20], cand[:8]), N_UAV)
    first_call_s = time.perf_counter() - start

    # ---- throughput of the evaluators, side by side
    xy = cand[configs]
    loop_rate = rate_per_s(lambda: [sum_rate(net, ue, xy[k]) for k in range(200)], 200)
    rows: list[list[str]] = []
    paths: list[tuple[str, Callable[[], object], int]] = [
        ("sum_rate per configuration (loop)", lambda: None, 0),
        ("sum_rate_batch (exact, chunked)", lambda: sum_rate_batch(net, ue, xy[:2000]), 2000),
        ("CandidateScorer numpy path", lambda: scorer._score_numpy(configs), len(configs)),
    ]
    if _kernels.HAVE_NUMBA:
        big = np.tile(configs, (10, 1))
        paths.append(("CandidateScorer numba (score)", lambda: scorer.score(big), len(big)))
    for name, fn, n in paths:
        r = loop_rate if n == 0 else rate_per_s(fn, n)
        rows.append([name, f"{r:,.0f}", f"{r / loop_rate:,.1f}×"])
    table(
        "Configurations per second (500 UEs, 4 UAVs + 1 GBS)",
        ["path", "configs/s", "vs loop"],
        rows,
    )

    # ---- exhaustive planner per decision
    rows = []
    results: dict[str, tuple[np.ndarray, float]] = {}
    for snap_name, ue_xy in snaps.items():
        variants: list[tuple[str, dict, int]] = []
        if _kernels.HAVE_NUMBA:
            variants += [("numba, branch and bound", {"backend": "numba"}, args.repeats)]
            variants += [("numba, no pruning", {"backend": "numba", "prune": False}, args.repeats)]
        if not args.skip_numpy:
            variants += [("numpy fallback, branch and bound", {"backend": "numpy"}, 1)]
        for label, kw, reps in variants:
            times = []
            for _ in range(reps):
                start = time.perf_counter()
                sc = CandidateScorer(net, ue_xy, cand)  # part of a decision
                idx, score = best_combination(sc, N_UAV, **kw)
                times.append(time.perf_counter() - start)
            results.setdefault(snap_name, (idx, score))
            assert list(idx) == list(results[snap_name][0]), "backends disagree"
            rows.append(
                [
                    snap_name,
                    label,
                    f"{1e3 * statistics.median(times):,.0f}",
                    str(reps),
                    f"{score / 1e9:.4f}",
                ]
            )
    table(
        f"Exhaustive planner, G = {GRID} (C(100, 4) = 3,921,225 configurations), per decision",
        ["snapshot", "backend", "ms (median)", "runs", "best Gbps"],
        rows,
    )
    jit = f"first call (cache load or compile): {first_call_s:.2f} s"
    if args.cold_jit and _kernels.HAVE_NUMBA:
        jit += f"; cold compile of both kernels: {cold_jit_seconds():.1f} CPU s"
    print(f"\nJIT: {jit}")

    # ---- sum rates to verify (issue 2), exact evaluator, mean channel
    rows = []
    quadrants = np.array([[1250.0, 1250.0], [3750.0, 1250.0], [1250.0, 3750.0], [3750.0, 3750.0]])
    for snap_name, ue_xy in snaps.items():
        sc = CandidateScorer(net, ue_xy, cand)
        centres = kmeans(ue_xy, N_UAV, np.random.default_rng(0), restarts=8)
        coord = local_search(sc, N_UAV)
        best_idx = results[snap_name][0] if snap_name in results else best_combination(sc, 4)[0]
        for label, uav_xy in [
            ("UAVs off (GBS only)", np.zeros((0, 2))),
            ("quadrant centres", quadrants),
            ("K-means (k-means++, 8 restarts)", centres),
            ("grid coordinate search (greedy + sweeps)", cand[coord]),
            ("exhaustive optimum on the grid", cand[best_idx]),
        ]:
            rows.append([snap_name, label, f"{sum_rate(net, ue_xy, uav_xy) / 1e9:.3f}"])
    table(
        "Sum rates (Gbps); issue 2 expects for 90 % in Section 1: quadrants ≈ 1.1, "
        "K-means ≈ 2.0-2.4, best grid ≈ 2.56",
        ["snapshot", "placement", "Gbps"],
        rows,
    )


if __name__ == "__main__":
    main()
