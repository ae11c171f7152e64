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
from uavctl.planners.hindsight import give_future_walk, planner_extras
from uavctl.planners.reference_trace import exhaustive_trace, read_stored_trace
from uavctl.ratios import DEFAULT_WINDOW, mean_window_ratios, window_ratios
from uavctl.resources import cache_dir as user_cache_dir
from uavctl.scenario import Scenario, load_scenario
from uavctl.train.reference import (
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
    planner: Any,
    scenario: Scenario,
    trajectory: np.ndarray,
    initial: np.ndarray,
    fading_seed: int,
    reach_fraction: float = 1.0,
) -> dict[str, Any]:
    """Sum rate per instant (with fading), decision times and UAV positions of one planner.

    A hindsight reference (`route-oracle`) is handed the whole walk first (its solve time is
    then outside the per-instant decision times, in `extra`). `reach_fraction` f < 1: a
    kinematic stand-in for vehicles that lag their setpoints (flown ones stop short, docs/dqn.md):
    each instant the UAVs cover f of the hop the planner asked for, are scored there and plan
    the next instant from there.
    """
    if not 0.0 < reach_fraction <= 1.0:
        raise ValueError(f"reach_fraction must be in (0, 1], got {reach_fraction}")
    network = scenario.network()
    planner.reset(initial)
    give_future_walk(planner, trajectory)
    uav = np.array(initial, dtype=np.float64)
    rates = np.empty(len(trajectory))
    decision_s = np.empty(len(trajectory))
    tracks = np.empty((len(trajectory), *uav.shape))
    for t in range(len(trajectory)):
        start = time.perf_counter()
        planned = np.asarray(planner.plan(trajectory[t], uav, t), dtype=np.float64)
        decision_s[t] = time.perf_counter() - start
        uav = planned if reach_fraction == 1.0 else uav + reach_fraction * (planned - uav)
        tracks[t] = uav
        rates[t], _ = score_positions(network, trajectory[t], uav, t, fading_seed, scenario.fading)
    return {
        "sum_rate_bps": rates,
        "decision_s": decision_s,
        "uav_xy_m": tracks,
        "extra": planner_extras(planner),
    }


def exhaustive_subsample(scenario: Scenario, seed: int, instants: int, stride: int) -> np.ndarray:
    """Exhaustive optimum's sum rate (with fading) at instants 0, stride, 2·stride … (cached).

    The exhaustive planner needs no history, so instants can be skipped; the ratio of a planner
    is then taken over the same subsample of its own full-horizon trace.
    """
    cache = (
        user_cache_dir() / f"exh_{scenario.content_hash[:16]}_s{seed}_T{instants}_k{stride}.json"
    )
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
    scenario: Scenario,
    seed: int,
    instants: int,
    use_exhaustive: bool = False,
    cache_dir: str | Path | None = None,
) -> tuple[str, np.ndarray]:
    """(label, sum rate per instant) of the reference planner, cached on disk.

    `use_exhaustive`: the grid exhaustive at every instant (`exhaustive_trace`: stored traces in
    scenarios/references/ first, then `cache_dir`); else `GridSearchReference`.
    """
    if use_exhaustive:
        ref = exhaustive_trace(scenario, seed, seed, instants, cache_dir or user_cache_dir())
        return "exhaustive", ref.sum_rate_bps
    return "gridsearch", gridsearch_trace(scenario, seed, instants, cache_dir)


def gridsearch_trace(
    scenario: Scenario, seed: int, instants: int, cache_dir: str | Path | None = None
) -> np.ndarray:
    """`GridSearchReference`'s sum rate per instant (stored / cached like the exhaustive's)."""
    from uavctl.planners.reference_trace import read_stored_trace

    stored = read_stored_trace("gridsearch", scenario, seed, instants)
    if stored is not None:
        return stored
    name = f"ref_gridsearch_{scenario.content_hash[:16]}_s{seed}_T{instants}.json"
    if (Path(cache_dir or user_cache_dir()) / name).is_file():
        return np.asarray(
            json.loads((Path(cache_dir or user_cache_dir()) / name).read_text())["sum_rate_bps"]
        )
    context = planning_context(scenario)
    trajectory = scenario.ue_trajectory(instants, seed)
    initial = initial_positions(scenario)
    trace = run_trace(GridSearchReference(context, seed), scenario, trajectory, initial, seed)
    cache = Path(cache_dir or user_cache_dir()) / name
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps({"sum_rate_bps": trace["sum_rate_bps"].tolist()}))
    return trace["sum_rate_bps"]


def _check_causal(specs: list[str], seeds: list[int], scenario_hash: str | None = None) -> None:
    """A planned route must not be planned on a walk it is evaluated on: neither the
    `planned-route` planner's nor a bundle's route prior (on the scenario it was planned on)."""
    from uavctl.planners.planned_route import DEFAULT_TRAINING_WALKS, parse_walks

    for spec in specs:
        name, _, arg = spec.partition(":")
        if name == "dqn":
            _check_route_prior_causal(spec, arg, seeds, scenario_hash)
            continue
        if name != "planned-route":
            continue
        head, sep, tail = arg.rpartition(":")
        if sep and tail.isdigit() and not head.endswith("@variant"):
            arg = head
        walks_text, _, source = arg.partition("@")
        planned = parse_walks(walks_text) if walks_text else DEFAULT_TRAINING_WALKS
        overlap = sorted(set(planned) & set(seeds))
        if overlap and not source:
            raise ValueError(
                f"{spec}: planned on walk(s) {overlap}, which are also evaluated (--seeds); "
                "a causal baseline must be planned on other walks"
            )


def _check_route_prior_causal(
    spec: str, path: str, seeds: list[int], scenario_hash: str | None
) -> None:
    from uavctl.policy.bundle import POLICY_JSON
    from uavctl.resources import ResourceError, resolve_policy

    try:
        doc = json.loads((resolve_policy(path) / POLICY_JSON).read_text(encoding="utf-8"))
    except (ResourceError, OSError, ValueError):
        return  # not readable here: loading the bundle names what is wrong
    planned_on = (doc.get("route_prior") or {}).get("planned_on") or {}
    if scenario_hash is not None and planned_on.get("scenario_hash") != scenario_hash:
        return  # planned on another scenario's walks
    overlap = sorted(set(planned_on.get("walks") or []) & set(seeds))
    if overlap:
        raise ValueError(
            f"{spec}: its route prior was planned on walk(s) {overlap}, which are also "
            "evaluated (--seeds); evaluate it on other walks"
        )


def per_instant_trace(
    planner: Any, scenario: Scenario, trajectory: np.ndarray, fading_seed: int, stride: int
) -> dict[str, Any]:
    """A history-free planner evaluated at instants 0, stride, … only (NaN elsewhere)."""
    network = scenario.network()
    rates = np.full(len(trajectory), np.nan)
    decision_s = np.full(len(trajectory), np.nan)
    uav = np.zeros((scenario.n_uavs, 2))
    for t in range(0, len(trajectory), stride):
        start = time.perf_counter()
        uav = np.asarray(planner.plan(trajectory[t], uav, t), dtype=np.float64)
        decision_s[t] = time.perf_counter() - start
        rates[t], _ = score_positions(network, trajectory[t], uav, t, fading_seed, scenario.fading)
    timed = decision_s[np.isfinite(decision_s)]
    return {"sum_rate_bps": rates, "decision_s": timed, "extra": planner_extras(planner)}


def _windows_on_stride(
    rates_sub: np.ndarray, ref_sub: np.ndarray, window: int, stride: int, instants: int
) -> list[dict[str, float]]:
    """Window ratios over subsampled traces (entry i = instant i·stride), in instants."""
    if stride == 1:
        return window_ratios(rates_sub, ref_sub, window)
    out = []
    t = np.arange(len(ref_sub)) * stride
    for a in range(0, instants, window):
        b = min(a + window, instants)
        sel = (t >= a) & (t < b)
        if sel.any():
            ratio = float(rates_sub[sel].mean() / ref_sub[sel].mean())
            out.append({"start": a, "end": b, "ratio": ratio})
    return out


def compare(
    scenario: Scenario,
    specs: list[str],
    seeds: list[int],
    instants: int | None = None,
    reference: bool = True,
    use_exhaustive: bool = False,
    exhaustive_stride: int = 0,
    window: int = DEFAULT_WINDOW,
    cache_dir: str | Path | None = None,
    progress: bool = False,
    use_stored: tuple[str, ...] = (),
    reference_stride: int = 1,
    reach_fraction: float = 1.0,
) -> dict[str, Any]:
    """Mean sum rates per planner and seed, and ratios to the reference, fixed and k-means.

    `reach_fraction` < 1: the planners' UAVs cover that share of each hop (`run_trace`); the
    reference stays the per-instant optimum.

    `use_stored`: baselines (e.g. `kmeans`) whose shipped traces (scenarios/references/) stand
    in for running them, where such a trace exists (no decision time then).
    `reference_stride` k > 1 (exhaustive reference only): the exhaustive runs at instants 0, k,
    2k, … and every ratio to it (full horizon and per window) is taken over those instants of
    the planner's full-horizon trace; a per-instant reference planner (`exhaustive-lattice`)
    is then also evaluated on those instants only. Mean sum rates stay full-horizon.

    With the exhaustive reference every planner also gets its per-window ratios
    (`window_ratios_to_exhaustive`, windows of `window` instants, mean over seeds, and per
    seed) and the worst window (`min_window_ratio_to_exhaustive`).
    """
    n_t = instants or scenario.instants
    _check_causal(specs, seeds, scenario.content_hash)
    context = planning_context(scenario)
    initial = initial_positions(scenario)
    out: dict[str, Any] = {
        "scenario": scenario.name,
        "scenario_hash": scenario.content_hash,
        "instants": n_t,
        "seeds": seeds,
        "window": window,
        "reference_stride": int(reference_stride),
        "reach_fraction": float(reach_fraction),
        "planners": {},
    }
    k = int(reference_stride)
    if k > 1 and not use_exhaustive:
        raise ValueError("reference_stride > 1 needs the exhaustive reference")
    per_ref: dict[str, list[float]] = {}  # means over the reference's instants
    per: dict[str, list[float]] = {}
    rates_per: dict[str, list[np.ndarray]] = {}
    extras: dict[str, list[dict[str, float]]] = {}
    ref_rates: list[np.ndarray] = []
    for seed in seeds:
        trajectory = scenario.ue_trajectory(n_t, seed)
        grid_positions = None
        if reference:
            if use_exhaustive:
                exh = exhaustive_trace(
                    scenario, seed, seed, n_t, cache_dir or user_cache_dir(), stride=k
                )
                label, ref = "exhaustive", exh.sum_rate_bps
                grid_positions = dict(zip(exh.instants.tolist(), exh.uav_xy_m, strict=True))
            else:
                label, ref = reference_trace(scenario, seed, n_t, False, cache_dir)
            per.setdefault(label, []).append(float(ref.mean()))
            per_ref.setdefault(label, []).append(float(ref.mean()))
            rates_per.setdefault(label, []).append(ref)
            ref_rates.append(ref)
            if exhaustive_stride:
                per.setdefault(label + "/sub", []).append(float(ref[::exhaustive_stride].mean()))
        for spec in specs:
            started = time.perf_counter()
            stored = (
                read_stored_trace(spec, scenario, seed, n_t)
                if spec in use_stored and reach_fraction == 1.0
                else None
            )
            if stored is not None:  # a shipped trace of a history-free baseline (verify)
                per.setdefault(spec, []).append(float(stored.mean()))
                per_ref.setdefault(spec, []).append(float(stored[::k].mean()))
                rates_per.setdefault(spec, []).append(stored[::k])
                extras.setdefault(spec, []).append({})
                continue
            planner = build_planner(spec, context, scenario)
            if grid_positions is not None and hasattr(planner, "grid_starts"):
                # exhaustive-lattice starts from the grid optimum it would compute anyway
                planner.grid_starts = grid_positions
            name = planner_label(spec)
            if k > 1 and hasattr(planner, "grid_starts"):  # per-instant: only where it counts
                trace = per_instant_trace(planner, scenario, trajectory, seed, k)
                per.setdefault(name, []).append(float(trace["sum_rate_bps"][::k].mean()))
            else:
                trace = run_trace(planner, scenario, trajectory, initial, seed, reach_fraction)
                per.setdefault(name, []).append(float(trace["sum_rate_bps"].mean()))
            per_ref.setdefault(name, []).append(float(trace["sum_rate_bps"][::k].mean()))
            rates_per.setdefault(name, []).append(trace["sum_rate_bps"][::k])
            extras.setdefault(name, []).append(trace["extra"])
            if exhaustive_stride:
                sub = float(trace["sum_rate_bps"][::exhaustive_stride].mean())
                per.setdefault(name + "/sub", []).append(sub)
            key = name + "/decision_ms_median"
            per.setdefault(key, []).append(float(np.median(trace["decision_s"]) * 1e3))
            if progress:
                print(
                    f"  {name} walk {seed}: {per[name][-1] / 1e6:.2f} Mbit/s "
                    f"({time.perf_counter() - started:.0f} s)",
                    file=sys.stderr,
                    flush=True,
                )
        if exhaustive_stride:
            exh_sub = exhaustive_subsample(scenario, seed, n_t, exhaustive_stride)
            per.setdefault("exhaustive_sub", []).append(float(exh_sub.mean()))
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
                num = per_ref[name] if base == ref_label else values
                ratios = [a / b for a, b in zip(num, per[base], strict=True)]
                entry[f"ratio_to_{base}_per_seed"] = ratios
                entry[f"ratio_to_{base}"] = float(np.mean(ratios))
        if ref_label == "exhaustive" and name != "exhaustive":
            per_seed = [
                _windows_on_stride(r, ref, window, k, n_t)
                for r, ref in zip(rates_per[name], ref_rates, strict=True)
            ]
            windows = mean_window_ratios(per_seed)
            entry["window_ratios_to_exhaustive"] = windows
            entry["window_ratios_to_exhaustive_per_seed"] = per_seed
            entry["min_window_ratio_to_exhaustive"] = min(w["ratio"] for w in windows)
        if exhaustive_stride and name + "/sub" in per:
            ratios = [a / b for a, b in zip(per[name + "/sub"], per["exhaustive_sub"], strict=True)]
            entry["ratio_to_exhaustive_subsample_per_seed"] = ratios
            entry["ratio_to_exhaustive_subsample"] = float(np.mean(ratios))
        if extras.get(name) and any(extras[name]):
            entry["extra_per_seed"] = extras[name]
        out["planners"][name] = entry
    out["reference"] = ref_label
    if exhaustive_stride:
        out["exhaustive_subsample"] = f"instants 0, {exhaustive_stride}, 2·{exhaustive_stride}, …"
    return out


def table_markdown(result: dict[str, Any]) -> str:
    """The full-horizon and worst-window ratios of every planner, one row each (Markdown)."""
    ref = result["reference"]
    seeds = result["seeds"]
    if ref is None:  # no reference planner ran: the sum rates themselves, no ratio column
        bases = ["kmeans", *(b for b in result.get("ratio_to", []) if b != "kmeans")]
        lines = [
            f"# `{result['scenario']}`, T = {result['instants']}, walks {seeds} "
            "(mean sum rate, Mbit/s, faded rates; no reference planner)",
            "",
            f"| planner | {' | '.join(f'walk {s}' for s in seeds)} | mean | "
            + " | ".join(f"/ {b}" for b in bases)
            + " |",
            "|---|" + "---:|" * (len(seeds) + 1 + len(bases)),
        ]
        for name, e in result["planners"].items():
            per_seed = e.get("mean_sum_rate_bps_per_seed") or []
            ratios = [e.get(f"ratio_to_{b}") for b in bases]
            lines.append(
                f"| {name} | {' | '.join(f'{r / 1e6:.1f}' for r in per_seed)} | "
                f"{e['mean_sum_rate_bps'] / 1e6:.1f} | "
                + " | ".join("" if r is None else f"{r:.3f}" for r in ratios)
                + " |"
            )
        return "\n".join(lines) + "\n"
    head = (
        f"| planner | {' | '.join(f'walk {s}' for s in seeds)} | mean / {ref} "
        f"| worst {result['window']}-instant window | mean sum rate (Mbit/s) |"
    )
    stride = result.get("reference_stride", 1)
    where = "every instant" if stride == 1 else f"instants 0, {stride}, 2·{stride}, …"
    lines = [
        f"# `{result['scenario']}`, T = {result['instants']}, walks {seeds} "
        f"(ratios to the {ref} reference at {where}, faded rates)",
        "",
        head,
        "|---|" + "---:|" * (len(seeds) + 3),
    ]
    for name, e in result["planners"].items():
        per_seed = e.get(f"ratio_to_{ref}_per_seed") or [1.0] * len(seeds)
        ratio = e.get(f"ratio_to_{ref}", 1.0)
        worst = e.get("min_window_ratio_to_exhaustive")
        lines.append(
            f"| {name} | {' | '.join(f'{r:.3f}' for r in per_seed)} | {ratio:.3f} | "
            f"{'' if worst is None else f'{worst:.3f}'} | {e['mean_sum_rate_bps'] / 1e6:.1f} |"
        )
    windows = {n: e["window_ratios_to_exhaustive"] for n, e in result["planners"].items()
               if "window_ratios_to_exhaustive" in e}  # fmt: skip
    if windows:
        first = next(iter(windows.values()))
        lines += [
            "",
            f"Per-window ratio to the exhaustive (mean of walks), windows of {result['window']}:",
            "",
            "| planner | " + " | ".join(f"{w['start']}–{w['end']}" for w in first) + " |",
            "|---|" + "---:|" * len(first),
        ]
        for name, ws in windows.items():
            lines.append(f"| {name} | " + " | ".join(f"{w['ratio']:.3f}" for w in ws) + " |")
    return "\n".join(lines) + "\n"


def write_report(result: dict[str, Any], out_dir: str | Path) -> dict[str, Path]:
    """compare.json, table.md and (with the exhaustive reference) window_ratio.png."""
    from uavctl.io import atomic_write_json, atomic_write_text
    from uavctl.ratios import plot_window_ratios

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "compare.json", "table": out / "table.md"}
    atomic_write_json(paths["json"], result)
    atomic_write_text(paths["table"], table_markdown(result))
    windows = {n: e["window_ratios_to_exhaustive"] for n, e in result["planners"].items()
               if "window_ratios_to_exhaustive" in e}  # fmt: skip
    if windows:
        paths["png"] = out / "window_ratio.png"
        plot_window_ratios(
            windows,
            paths["png"],
            f"{result['scenario']}: per-{result['window']}-instant ratio to the exhaustive "
            f"(mean of walks {result['seeds']})",
            "exhaustive",
        )
    return paths


RESULTS_PROTOCOL = (
    "uavctl.train.evaluate.compare: eval walk + fading seed = seed, "
    "planners on the mean channel, sum rates with the scenario's fading"
)


def measure_results(
    bundle_dir: str | Path,
    seeds: list[int] | None,
    instants: int | None,
    reference: str = "gridsearch",
    window: int = DEFAULT_WINDOW,
    cache_dir: str | Path | None = None,
    use_stored: tuple[str, ...] = (),
    reference_stride: int = 1,
) -> dict[str, Any]:
    """The `results` entry of a bundle, measured on it now (what `record_results` stores).

    `reference_stride` k > 1 (exhaustive only): the exhaustive at every k-th instant, ratios
    over those instants (`compare`); recorded in the results and their command.

    The bundle beside fixed, k-means and the reference (`gridsearch`, or `exhaustive`: the grid
    exhaustive at every instant, which adds the per-window ratios), on walks `seeds` (walk and
    fading seed = seed) over `instants` (default T).
    """
    from uavctl.policy.bundle import POLICY_JSON

    if reference not in ("gridsearch", "exhaustive"):
        raise ValueError(f"reference must be gridsearch or exhaustive, got {reference!r}")
    bundle_dir = Path(bundle_dir)
    doc = json.loads((bundle_dir / POLICY_JSON).read_text())
    scenario = load_scenario(doc["scenario"]["path"])
    seeds = seeds or [scenario.seeds.walk]
    spec = f"dqn:{bundle_dir}"
    use_exhaustive = reference == "exhaustive"
    result = compare(
        scenario, [spec, "fixed", "kmeans"], seeds, instants, True, use_exhaustive, 0, window,
        cache_dir, use_stored=use_stored, reference_stride=reference_stride,
    )  # fmt: skip
    mine = result["planners"][planner_label(spec)]
    command = ["uavctl", "bundle", "measure", str(bundle_dir), "--seeds", *map(str, seeds)]
    command += ["--instants", str(result["instants"]), "--reference", reference]
    if use_exhaustive:
        command += ["--window", str(window)]
    if reference_stride > 1:
        command += ["--reference-stride", str(reference_stride)]
    return {
        "protocol": RESULTS_PROTOCOL,
        "command": command,
        "scenario_hash": scenario.content_hash,
        "seeds": seeds,
        "instants": result["instants"],
        "reference": result["reference"],
        **({"window": window} if use_exhaustive else {}),
        **({"reference_stride": reference_stride} if reference_stride > 1 else {}),
        **{k: v for k, v in mine.items()},
        "baselines": {k: v for k, v in result["planners"].items() if k != planner_label(spec)},
    }


def record_results(
    bundle_dir: str | Path,
    seeds: list[int] | None,
    instants: int | None,
    reference: str = "gridsearch",
    window: int = DEFAULT_WINDOW,
    cache_dir: str | Path | None = None,
    reference_stride: int = 1,
) -> dict[str, Any]:
    """Evaluate a bundle beside fixed/k-means/reference and store the numbers in policy.json."""
    from uavctl.io import atomic_write_text
    from uavctl.policy.bundle import POLICY_JSON

    bundle_dir = Path(bundle_dir)
    results = measure_results(
        bundle_dir, seeds, instants, reference, window, cache_dir,
        reference_stride=reference_stride,
    )  # fmt: skip
    doc = json.loads((bundle_dir / POLICY_JSON).read_text())
    doc["results"] = results
    atomic_write_text(bundle_dir / POLICY_JSON, json.dumps(doc, indent=2) + "\n")
    return results


def main(argv: list[str] | None = None) -> int:
    from uavctl.variants import load_variant

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--scenario", default="scenarios/paper.toml", help="a scenario file or variant:INDEX"
    )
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
    parser.add_argument(
        "--window", type=int, default=DEFAULT_WINDOW, help="instants per window (ratios)"
    )
    parser.add_argument(
        "--reference-stride",
        type=int,
        default=1,
        help="with --exhaustive: run it at every k-th instant only, ratios over those instants",
    )
    parser.add_argument(
        "--cache-dir", default=None, help="reference traces (default: the user cache folder)"
    )
    parser.add_argument("--out", default=None, help="write the JSON result here")
    parser.add_argument(
        "--report", default=None, metavar="DIR", help="write compare.json, table.md, PNG here"
    )
    parser.add_argument("--progress", action="store_true", help="one line per planner and walk")
    parser.add_argument(
        "--no-reference",
        action="store_true",
        help="no reference search (large fleets, where it is the cost): ratios to fixed, "
        "k-means and --ratio-to only",
    )
    parser.add_argument(
        "--ratio-to",
        action="append",
        default=[],
        metavar="SPEC",
        help="also each planner's ratio to this one (one of --planner; repeatable), per walk",
    )
    parser.add_argument(
        "--reach-fraction",
        type=float,
        default=1.0,
        metavar="F",
        help="the UAVs cover F of each planned hop, then plan from there: vehicles that lag "
        "their setpoints, kinematically (default 1: they arrive)",
    )
    ns = parser.parse_args(argv)
    if not 0.0 < ns.reach_fraction <= 1.0:
        parser.error(f"--reach-fraction must be in (0, 1], got {ns.reach_fraction}")
    scenario = load_variant(ns.scenario)
    specs = [*ns.planners, "fixed", "kmeans"]
    specs = list(dict.fromkeys(specs))
    for base in ns.ratio_to:
        if base not in specs:
            parser.error(f"--ratio-to {base}: not one of the planners {specs}")
    result = compare(
        scenario, specs, ns.seeds, ns.instants, not ns.no_reference, ns.exhaustive,
        ns.exhaustive_stride, ns.window, ns.cache_dir, ns.progress,
        reference_stride=ns.reference_stride, reach_fraction=ns.reach_fraction,
    )  # fmt: skip
    for base in ns.ratio_to:  # the same per-walk means, divided walk by walk
        label = planner_label(base)
        den = result["planners"][label]["mean_sum_rate_bps_per_seed"]
        for name, e in result["planners"].items():
            if name != label:
                ratios = [a / b for a, b in zip(e["mean_sum_rate_bps_per_seed"], den, strict=True)]
                e[f"ratio_to_{label}_per_seed"] = ratios
                e[f"ratio_to_{label}"] = float(np.mean(ratios))
    result["ratio_to"] = [planner_label(b) for b in ns.ratio_to]
    result["command"] = ["python", "-m", "uavctl.train.evaluate", *(argv or sys.argv[1:])]
    text = json.dumps(result, indent=2)
    if ns.out:
        Path(ns.out).write_text(text + "\n")
    if ns.report:
        write_report(result, ns.report)
    for name, e in result["planners"].items():
        ratio = e.get(f"ratio_to_{result['reference']}", 1.0)
        sub = e.get("ratio_to_exhaustive_subsample", float("nan"))
        worst = e.get("min_window_ratio_to_exhaustive", float("nan"))
        extra = "".join(
            f"  to {planner_label(b)} {e[f'ratio_to_{planner_label(b)}']:.4f}"
            for b in ns.ratio_to
            if f"ratio_to_{planner_label(b)}" in e
        )
        km = e.get("ratio_to_kmeans", float("nan"))
        ms = e.get("decision_ms_median")
        print(
            f"{name:>24}: {e['mean_sum_rate_bps'] / 1e6:9.2f} Mbit/s  ratio to ref {ratio:.4f}"
            f"  worst window {worst:.4f}  to exhaustive (subsample) {sub:.4f}  to kmeans "
            f"{km:.4f}{extra}  decision median {'-' if ms is None else f'{ms:.3f} ms'}"
        )
    if ns.report:
        print(table_markdown(result))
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
