"""Measured sum rates of DQN bundles beside fixed / k-means / the exhaustive reference.

Same protocol as `uavctl eval` (it uses its scoring): every planner runs over the same UE walk;
planners decide on the mean channel, sum rates use the scenario's fading; `seed` replaces both
the walk and the fading seed, as `uavctl eval --seed` does. The reference is the exhaustive
planner when `uavctl.planners.exhaustive` exists and `use_exhaustive` is set, otherwise
`GridSearchReference` (same grid and objective, iterated best response); reference traces are
cached in the user cache folder (`uavctl.resources.cache_dir`) per (scenario hash, seed, instants).

    python -m uavctl.train.evaluate --scenario scenarios/paper.toml --seeds 1 2 3 \
        --planner dqn:policies/paper-dqn --planner dqn:policies/dqn-grid
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.evaluation import score_positions
from uavctl.planners import make_planner, planner_label, planning_context
from uavctl.scenario import Scenario, load_scenario
from uavctl.train.reference import (
    CACHE_DIR,
    ExhaustiveTrackingPlanner,
    GridSearchReference,
    initial_positions,
)


def build_planner(spec: str, context: Any, scenario: Scenario) -> Any:
    """`make_planner` plus the training-side diagnostics: `tracking:K` = exhaustive tracking
    (targets recomputed every K instants, one step per instant)."""
    if spec.startswith("tracking"):
        _, _, k = spec.partition(":")
        return ExhaustiveTrackingPlanner(context, int(k or 1))
    return make_planner(spec, context, scenario)


def run_trace(
    planner: Any, scenario: Scenario, trajectory: np.ndarray, initial: np.ndarray, fading_seed: int
) -> dict[str, Any]:
    """Sum rate per instant (with fading) and decision times of one planner."""
    network = scenario.network()
    planner.reset(initial)
    uav = np.array(initial, dtype=np.float64)
    rates = np.empty(len(trajectory))
    decision_s = np.empty(len(trajectory))
    for t in range(len(trajectory)):
        start = time.perf_counter()
        uav = np.asarray(planner.plan(trajectory[t], uav, t), dtype=np.float64)
        decision_s[t] = time.perf_counter() - start
        rates[t], _ = score_positions(network, trajectory[t], uav, t, fading_seed, scenario.fading)
    return {"sum_rate_bps": rates, "decision_s": decision_s}


def exhaustive_subsample(scenario: Scenario, seed: int, instants: int, stride: int) -> np.ndarray:
    """Exhaustive optimum's sum rate (with fading) at instants 0, stride, 2·stride … (cached).

    The exhaustive planner needs no history, so instants can be skipped; the ratio of a planner
    is then taken over the same subsample of its own full-horizon trace.
    """
    cache = CACHE_DIR / f"exh_{scenario.content_hash[:16]}_s{seed}_T{instants}_k{stride}.json"
    if cache.is_file():
        return np.asarray(json.loads(cache.read_text())["sum_rate_bps"])
    context = planning_context(scenario)
    planner = make_planner("exhaustive", context, scenario)
    trajectory = scenario.ue_trajectory(instants, seed)
    network = scenario.network()
    rates = []
    for t in range(0, instants, stride):
        uav = planner.plan(trajectory[t], initial_positions(scenario), t)
        rates.append(score_positions(network, trajectory[t], uav, t, seed, scenario.fading)[0])
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps({"sum_rate_bps": rates}))
    return np.asarray(rates)


def reference_trace(
    scenario: Scenario, seed: int, instants: int, use_exhaustive: bool = False
) -> tuple[str, np.ndarray]:
    """(label, sum rate per instant) of the reference planner, cached on disk."""
    label = "exhaustive" if use_exhaustive else "gridsearch"
    cache = CACHE_DIR / f"ref_{label}_{scenario.content_hash[:16]}_s{seed}_T{instants}.json"
    if cache.is_file():
        return label, np.asarray(json.loads(cache.read_text())["sum_rate_bps"])
    context = planning_context(scenario)
    trajectory = scenario.ue_trajectory(instants, seed)
    initial = initial_positions(scenario)
    planner = (
        make_planner("exhaustive", context, scenario)
        if use_exhaustive
        else (GridSearchReference(context, seed))
    )
    trace = run_trace(planner, scenario, trajectory, initial, seed)
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps({"sum_rate_bps": trace["sum_rate_bps"].tolist()}))
    return label, trace["sum_rate_bps"]


def compare(
    scenario: Scenario,
    specs: list[str],
    seeds: list[int],
    instants: int | None = None,
    reference: bool = True,
    use_exhaustive: bool = False,
    exhaustive_stride: int = 0,
) -> dict[str, Any]:
    """Mean sum rates per planner and seed, and ratios to the reference, fixed and k-means."""
    n_t = instants or scenario.instants
    context = planning_context(scenario)
    initial = initial_positions(scenario)
    out: dict[str, Any] = {
        "scenario": scenario.name,
        "instants": n_t,
        "seeds": seeds,
        "planners": {},
    }
    per: dict[str, list[float]] = {}
    for seed in seeds:
        trajectory = scenario.ue_trajectory(n_t, seed)
        for spec in specs:
            planner = build_planner(spec, context, scenario)
            trace = run_trace(planner, scenario, trajectory, initial, seed)
            per.setdefault(planner_label(spec), []).append(float(trace["sum_rate_bps"].mean()))
            if exhaustive_stride:
                sub = float(trace["sum_rate_bps"][::exhaustive_stride].mean())
                per.setdefault(planner_label(spec) + "/sub", []).append(sub)
            key = planner_label(spec) + "/decision_ms_median"
            per.setdefault(key, []).append(float(np.median(trace["decision_s"]) * 1e3))
        if reference:
            label, ref = reference_trace(scenario, seed, n_t, use_exhaustive)
            per.setdefault(label, []).append(float(ref.mean()))
            if exhaustive_stride:
                per.setdefault(label + "/sub", []).append(float(ref[::exhaustive_stride].mean()))
        if exhaustive_stride:
            exh = exhaustive_subsample(scenario, seed, n_t, exhaustive_stride)
            per.setdefault("exhaustive_sub", []).append(float(exh.mean()))
    ref_label = next((k for k in ("exhaustive", "gridsearch") if k in per), None)
    for name, values in per.items():
        if name.endswith(("/decision_ms_median", "/sub")) or name == "exhaustive_sub":
            continue
        entry: dict[str, Any] = {
            "mean_sum_rate_bps_per_seed": values,
            "mean_sum_rate_bps": float(np.mean(values)),
        }
        # a reference computed outside the timed loop has no decision time: null, not NaN (JSON)
        timed = per.get(name + "/decision_ms_median")
        entry["decision_ms_median"] = float(np.mean(timed)) if timed else None
        for base in (ref_label, "fixed", "kmeans"):
            if base and base in per and base != name:
                ratios = [a / b for a, b in zip(values, per[base], strict=True)]
                entry[f"ratio_to_{base}_per_seed"] = ratios
                entry[f"ratio_to_{base}"] = float(np.mean(ratios))
        if exhaustive_stride and name + "/sub" in per:
            ratios = [a / b for a, b in zip(per[name + "/sub"], per["exhaustive_sub"], strict=True)]
            entry["ratio_to_exhaustive_subsample_per_seed"] = ratios
            entry["ratio_to_exhaustive_subsample"] = float(np.mean(ratios))
        out["planners"][name] = entry
    out["reference"] = ref_label
    if exhaustive_stride:
        out["exhaustive_subsample"] = f"instants 0, {exhaustive_stride}, 2·{exhaustive_stride}, …"
    return out


def record_results(bundle_dir: str | Path, seeds: list[int] | None, instants: int | None) -> None:
    """Evaluate a bundle beside fixed/k-means/reference and store the numbers in policy.json."""
    from uavctl.policy.bundle import POLICY_JSON

    bundle_dir = Path(bundle_dir)
    doc = json.loads((bundle_dir / POLICY_JSON).read_text())
    scenario = load_scenario(doc["scenario"]["path"])
    seeds = seeds or [scenario.seeds.walk]
    spec = f"dqn:{bundle_dir}"
    result = compare(scenario, [spec, "fixed", "kmeans"], seeds, instants)
    mine = result["planners"][planner_label(spec)]
    doc["results"] = {
        "protocol": "uavctl.train.evaluate.compare: eval walk + fading seed = seed, "
        "planners on the mean channel, sum rates with the scenario's fading",
        "seeds": seeds,
        "instants": result["instants"],
        "reference": result["reference"],
        **{k: v for k, v in mine.items()},
        "baselines": {k: v for k, v in result["planners"].items() if k != planner_label(spec)},
    }
    tmp = bundle_dir / (POLICY_JSON + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    tmp.replace(bundle_dir / POLICY_JSON)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenario", default="scenarios/paper.toml")
    parser.add_argument("--planner", action="append", dest="planners", default=[])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--instants", type=int, default=None)
    parser.add_argument("--exhaustive", action="store_true", help="reference = exhaustive planner")
    parser.add_argument(
        "--exhaustive-stride",
        type=int,
        default=0,
        help="also ratio to exhaustive every k-th instant",
    )
    parser.add_argument("--out", default=None, help="write the JSON result here")
    ns = parser.parse_args(argv)
    scenario = load_scenario(ns.scenario)
    specs = [*ns.planners, "fixed", "kmeans"]
    result = compare(
        scenario, specs, ns.seeds, ns.instants, True, ns.exhaustive, ns.exhaustive_stride
    )
    text = json.dumps(result, indent=2)
    if ns.out:
        Path(ns.out).write_text(text + "\n")
    for name, e in result["planners"].items():
        ratio = e.get(f"ratio_to_{result['reference']}", 1.0)
        sub = e.get("ratio_to_exhaustive_subsample", float("nan"))
        print(
            f"{name:>24}: {e['mean_sum_rate_bps'] / 1e6:9.2f} Mbit/s  ratio to ref {ratio:.4f}"
            f"  to exhaustive (subsample) {sub:.4f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())


def route_analysis(bundle_dir: str | Path, seeds: list[int], instants: int | None = None) -> dict:
    """How a bundle's UAV routes depend on the users: identical across walks? cycles?

    With the paper's observation (own x, y) a UAV's next position is a function of its current
    position only, so its route is the same for every UE walk and, on a finite lattice, ends in a
    fixed point or a cycle. Returns per UAV the instant the route first revisits a position and
    the cycle length, and whether the routes differ between the walks.
    """
    from uavctl.planners.dqn import DQNPlanner

    routes = []
    scenario = None
    for seed in seeds:
        planner = DQNPlanner.from_bundle(bundle_dir, _context_for(bundle_dir))
        scenario = load_scenario(planner.bundle.metadata["scenario"]["path"])
        n_t = instants or scenario.instants
        traj = scenario.ue_trajectory(n_t, seed)
        uav = planner.bundle.initial_uav_xy_m
        path = [uav]
        for t in range(n_t):
            uav = planner.plan(traj[t], uav, t)
            path.append(uav)
        routes.append(np.array(path))
    routes_arr = np.array(routes)  # (S, T+1, M, 2)
    per_uav = []
    for j in range(routes_arr.shape[2]):
        seen: dict[tuple[float, float], int] = {}
        first_revisit, cycle = None, None
        for t, p in enumerate(routes_arr[0, :, j]):
            key = (round(float(p[0]), 3), round(float(p[1]), 3))
            if key in seen:
                first_revisit, cycle = t, t - seen[key]
                break
            seen[key] = t
        per_uav.append({"first_revisit_instant": first_revisit, "cycle_length": cycle})
    return {
        "routes_identical_across_walks": bool(np.all(routes_arr == routes_arr[:1])),
        "distinct_positions_per_uav": [
            len({tuple(p) for p in routes_arr[0, :, j].round(3)})
            for j in range(routes_arr.shape[2])
        ],
        "per_uav": per_uav,
    }


def _context_for(bundle_dir: str | Path) -> Any:
    from uavctl.policy import load_bundle

    b = load_bundle(bundle_dir)
    return planning_context(load_scenario(b.metadata["scenario"]["path"]))
