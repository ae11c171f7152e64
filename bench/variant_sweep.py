"""Planners and filter margins over many crowd variants at once: each variant and walk flown by
every planner, and by a bundle with its action filter's margin set to each of `--margins`
(throughout the run), scored against the grid exhaustive at every `--stride`-th instant
(cached). One JSON line per run as it ends, then the mean, the worst run and the count above
K-means for each column, and the results written once, atomically.

    python bench/variant_sweep.py --variants 10030-10039 10044-10048 10050-10054 10060-10069 \
        --seeds 1 2 --margins 0.5 0.4 0.3 0.2 0.15 0.1 0.05 --planners kmeans hill-climb
    python bench/variant_sweep.py --variants 10070-10119 --seeds 1 --planners \
        dqn:policies/dqn-gain-lead-route dqn:policies/dqn-gain-lead-counts hill-climb kmeans
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.io import atomic_write_json
from uavctl.planners import make_planner, planning_context
from uavctl.planners.dqn import DQNPlanner
from uavctl.planners.reference_trace import exhaustive_trace
from uavctl.policy import load_bundle
from uavctl.resources import cache_dir
from uavctl.train.evaluate import run_trace
from uavctl.train.reference import initial_positions
from uavctl.variants import load_variant


def parse_ranges(texts: list[str]) -> list[int]:
    """["10030-10032", "10040"] → [10030, 10031, 10032, 10040]."""
    out: list[int] = []
    for text in texts:
        low, _, high = text.partition("-")
        out += range(int(low), int(high or low) + 1)
    return out


def one_run(job: tuple[int, int, argparse.Namespace]) -> dict[str, Any]:
    """Every column on variant `n`, walk `seed`: ratio of mean sum rates to the exhaustive's,
    both at the exhaustive's instants."""
    n, seed, a = job
    sc = load_variant(f"variant:{n}")
    ctx = planning_context(sc)
    start = initial_positions(sc)
    walk = sc.ue_trajectory(sc.instants, seed)
    k = a.stride
    ref = exhaustive_trace(sc, seed, seed, sc.instants, cache_dir(), stride=k).sum_rate_bps
    out: dict[str, Any] = {"variant": n, "seed": seed}
    if a.margins:
        source = load_bundle(a.bundle)
        assert source.action_filter is not None, f"{a.bundle} has no action filter to set"
        for pct in a.margins:
            narrowed = dataclasses.replace(source.action_filter, max_loss_pct=pct)
            bundle = dataclasses.replace(source, action_filter=narrowed)
            rates = run_trace(DQNPlanner(ctx, bundle), sc, walk, start, seed)["sum_rate_bps"]
            out[f"margin:{pct:g}"] = float(rates[::k].mean() / ref.mean())
    for spec in a.planners:
        rates = run_trace(make_planner(spec, ctx, sc), sc, walk, start, seed)["sum_rate_bps"]
        out[spec] = float(rates[::k].mean() / ref.mean())
    print(json.dumps(out), flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", nargs="+", required=True, help="N or N-M each")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1], help="walk seeds")
    ap.add_argument("--bundle", default="policies/dqn-gain-lead-counts", help="for --margins")
    ap.add_argument("--margins", type=float, nargs="*", default=[], help="filter margins, points")
    ap.add_argument("--planners", nargs="*", default=["kmeans"], help="planner specs")
    ap.add_argument("--stride", type=int, default=25, help="the exhaustive's stride (cached)")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="also write the runs (JSON)")
    a = ap.parse_args(argv)
    if a.out is not None and a.out.exists():
        ap.error(f"--out {a.out} exists; pick a new path (results are never overwritten)")
    jobs = [(n, s, a) for n in parse_ranges(a.variants) for s in a.seeds]
    with Pool(a.processes) as pool:
        runs = pool.map(one_run, jobs, chunksize=1)
    columns = [key for key in runs[0] if key not in ("variant", "seed")]
    summary = {}
    for key in columns:
        values = [r[key] for r in runs]
        above = sum(r[key] > r["kmeans"] for r in runs) if "kmeans" in runs[0] else None
        summary[key] = {"mean": float(np.mean(values)), "worst": min(values), "above_kmeans": above}
        shown = "" if above is None else f", above K-means on {above} of {len(runs)}"
        print(f"{key}: mean {np.mean(values):.4f}, worst run {min(values):.3f}{shown}")
    if a.out is not None:
        args = {k: str(v) for k, v in vars(a).items()}
        atomic_write_json(a.out, {"args": args, "summary": summary, "runs": runs})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
