"""Offline comparison of planners on one UE trajectory and one channel (`uavctl eval`).

Every planner sees the same UE positions and, at each instant, the same fading draw. Planners
decide on the mean channel; reported sum rates use the scenario's fading. Outputs (written
atomically): `sum_rate.csv`, `summary.json`, `sum_rate.png` (the paper's Fig. 5),
`snapshot.png` (Fig. 3) and `table.md` (Table I).
"""

from __future__ import annotations

import csv
import io
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uavctl import plotting
from uavctl.io import atomic_write_json, atomic_write_text
from uavctl.netmodel.network import Network, evaluate, fading_gains
from uavctl.planners import (
    initial_uav_positions,
    make_planner,
    planner_label,
    planning_context,
)
from uavctl.planners.base import FloatArray, Planner, PlanningContext
from uavctl.planners.hindsight import give_future_walk, planner_extras
from uavctl.ratios import DEFAULT_WINDOW, plot_window_ratios, window_ratios
from uavctl.scenario import Scenario


def make_eval_planner(spec: str, context: PlanningContext, scenario: Scenario) -> Planner:
    """`make_planner` plus the specs that live beside the exhaustive search (docs/scale.md):
    `local` (local search from greedy / K-means, the large-fleet reference) and
    `exhaustive:BACKEND` (e.g. `exhaustive:torch`, the search on torch tensors / a GPU)."""
    if spec == "local":
        from uavctl.planners.exhaustive import LocalSearchPlanner

        return LocalSearchPlanner(context)
    if spec.startswith("exhaustive:"):
        from uavctl.planners.exhaustive import ExhaustivePlanner

        return ExhaustivePlanner(context, backend=spec.split(":", 1)[1])  # type: ignore[arg-type]
    return make_planner(spec, context, scenario)


# The paper's Table I (Intel Core i5-4430, 10 runs averaged), for comparison in table.md.
PAPER_PROCESSING_MS = {"dqn": 210.0, "exhaustive": 4117.0, "kmeans": 387.0, "fixed": 0.0}


@dataclass
class PlannerTrace:
    """What one planner did over the horizon."""

    label: str
    sum_rate_bps: FloatArray  # (T,)
    decision_s: FloatArray  # (T,) wall time of plan()
    uav_xy_m: FloatArray  # (T, M, 2)
    serving_bs: np.ndarray  # (T, U) int16, index into UAVs then GBSs
    transmits: bool = True
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def mean_sum_rate_bps(self) -> float:
        return float(np.mean(self.sum_rate_bps))


def channel_seeds(scenario: Scenario, seed: int | None) -> tuple[int, int]:
    """(walk seed, fading seed): the scenario's, or both replaced by `--seed`."""
    if seed is None:
        return scenario.seeds.walk, scenario.seeds.fading
    return seed, seed


def score_positions(
    network: Network,
    ue_xy_m: FloatArray,
    uav_xy_m: FloatArray,
    instant: int,
    fading_seed: int,
    fading_model: str,
    transmits: bool = True,
) -> tuple[float, np.ndarray]:
    """Sum rate with the scenario's fading at an instant, and the serving BS of every UE.

    The fading draw covers all M UAVs and G GBSs whether or not the UAVs transmit, so `off`
    sees the same ground channel as every other planner.
    """
    n_uav = len(uav_xy_m)
    h = fading_gains(fading_seed, instant, len(ue_xy_m), n_uav + network.n_gbs, fading_model)  # type: ignore[arg-type]
    if transmits:
        snap = evaluate(network, ue_xy_m, uav_xy_m, h)
        return snap.sum_rate_bps, snap.serving_bs
    h_ground = None if h is None else h[:, n_uav:]
    snap = evaluate(network, ue_xy_m, np.zeros((0, 2)), h_ground)
    return snap.sum_rate_bps, snap.serving_bs + n_uav


def run_planner(
    spec: str,
    scenario: Scenario,
    context: PlanningContext,
    trajectory: FloatArray,
    initial_xy_m: FloatArray,
    fading_seed: int,
    on_instant: Callable[[], None] | None = None,
    planner: Planner | None = None,
) -> PlannerTrace:
    # `planner`: a ready one (uavctl.distributed replays precomputed decisions through it)
    planner = planner if planner is not None else make_eval_planner(spec, context, scenario)
    planner.reset(initial_xy_m)
    give_future_walk(planner, trajectory)  # only hindsight references (route-oracle) take it
    transmits = bool(getattr(planner, "transmits", True))
    n_t = len(trajectory)
    rates = np.empty(n_t)
    decision_s = np.empty(n_t)
    tracks = np.empty((n_t, scenario.n_uavs, 2))
    serving = np.empty((n_t, trajectory.shape[1]), dtype=np.int16)
    uav = np.array(initial_xy_m, dtype=np.float64)
    network = context.network
    for t in range(n_t):
        start = time.perf_counter()
        uav = np.asarray(planner.plan(trajectory[t], uav, t), dtype=np.float64)
        decision_s[t] = time.perf_counter() - start
        tracks[t] = uav
        rates[t], serving[t] = score_positions(
            network, trajectory[t], uav, t, fading_seed, scenario.fading, transmits
        )
        if on_instant is not None:
            on_instant()
    trace = PlannerTrace(planner_label(spec), rates, decision_s, tracks, serving, transmits)
    trace.extra.update(planner_extras(planner))
    return trace


@dataclass
class EvaluationResult:
    scenario: Scenario
    instants: int
    walk_seed: int
    fading_seed: int
    trajectory: FloatArray
    initial_xy_m: FloatArray
    traces: list[PlannerTrace]


def run_evaluation(
    scenario: Scenario,
    planner_specs: Sequence[str],
    instants: int | None = None,
    seed: int | None = None,
    progress: bool = True,
) -> EvaluationResult:
    """Run every planner over the same UE trajectory and channel."""
    from tqdm import tqdm

    n_t = instants or scenario.instants
    if n_t < 1:
        raise ValueError(f"--instants must be ≥ 1, got {n_t}")
    walk_seed, fading_seed = channel_seeds(scenario, seed)
    trajectory = scenario.ue_trajectory(n_t, walk_seed)
    context = planning_context(scenario)
    initial = initial_uav_positions(context, trajectory[0])
    traces = []
    with tqdm(
        total=n_t * len(planner_specs), disable=not progress, unit="instant", dynamic_ncols=True
    ) as bar:
        for spec in planner_specs:
            bar.set_description(planner_label(spec))
            traces.append(
                run_planner(
                    spec, scenario, context, trajectory, initial, fading_seed, lambda: bar.update()
                )
            )
    return EvaluationResult(scenario, n_t, walk_seed, fading_seed, trajectory, initial, traces)


def summary_dict(result: EvaluationResult) -> dict:
    s = result.scenario
    reference = next((t for t in result.traces if t.label == "exhaustive"), None)
    planners: dict[str, dict] = {}
    for trace in result.traces:
        # a trace without decision times (a replayed flight: NaN) gets None, not NaN, in JSON
        timed = bool(np.all(np.isfinite(trace.decision_s)))
        entry: dict[str, float | None] = {
            "mean_sum_rate_bps": trace.mean_sum_rate_bps,
            "decision_ms_median": float(np.median(trace.decision_s) * 1e3) if timed else None,
            "decision_ms_mean": float(np.mean(trace.decision_s) * 1e3) if timed else None,
            "decision_ms_max": float(np.max(trace.decision_s) * 1e3) if timed else None,
        }
        if reference is not None:
            entry["ratio_to_exhaustive"] = trace.mean_sum_rate_bps / reference.mean_sum_rate_bps
            if trace is not reference:  # and per window: a mean can hide a phase lost
                windows = window_ratios(trace.sum_rate_bps, reference.sum_rate_bps)
                entry["window_ratios_to_exhaustive"] = windows  # type: ignore[assignment]
                entry["min_window_ratio_to_exhaustive"] = min(w["ratio"] for w in windows)
        entry.update(trace.extra)
        planners[trace.label] = entry
    return {
        "scenario": s.name,
        "scenario_hash": s.content_hash,
        "instants": result.instants,
        "walk_seed": result.walk_seed,
        "fading_seed": result.fading_seed,
        "fading": s.fading,
        "initial_uav_xy_m": result.initial_xy_m.tolist(),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or None,
            "python": platform.python_version(),
        },
        "planners": planners,
    }


def write_outputs(result: EvaluationResult, out_dir: str | Path) -> dict[str, Path]:
    """Write the CSV, JSON, plots and table; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "csv": out / "sum_rate.csv",
        "summary": out / "summary.json",
        "sum_rate_png": out / "sum_rate.png",
        "snapshot_png": out / "snapshot.png",
        "table": out / "table.md",
    }
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["instant", *[f"{t.label}_bps" for t in result.traces]])
    for k in range(result.instants):
        writer.writerow([k, *[f"{t.sum_rate_bps[k]:.6f}" for t in result.traces]])
    atomic_write_text(paths["csv"], buf.getvalue())
    summary = summary_dict(result)
    atomic_write_json(paths["summary"], summary)
    atomic_write_text(paths["table"], table_markdown(summary))
    plotting.plot_sum_rate(
        [(t.label, t.sum_rate_bps) for t in result.traces],
        paths["sum_rate_png"],
        f"Sum rate per method — {result.scenario.name}",
    )
    windows = {
        label: entry["window_ratios_to_exhaustive"]
        for label, entry in summary["planners"].items()
        if "window_ratios_to_exhaustive" in entry
    }
    if windows:
        paths["window_ratio_png"] = out / "window_ratio.png"
        plot_window_ratios(
            windows,
            paths["window_ratio_png"],
            f"Ratio to the exhaustive per {DEFAULT_WINDOW}-instant window — {result.scenario.name}",
            "exhaustive",
        )
    plotting.plot_snapshot(result, paths["snapshot_png"])
    return paths


def table_markdown(summary: dict) -> str:
    lines = [
        f"# Processing time per decision — scenario `{summary['scenario']}`, "
        f"{summary['instants']} instants",
        "",
        f"Machine: {summary['machine']['platform']} (Python {summary['machine']['python']}).",
        "The paper's Table I was measured on an Intel Core i5-4430, averaged over 10 runs.",
        "",
        "| method | mean sum rate (Mbit/s) | ratio to exhaustive "
        f"| worst {DEFAULT_WINDOW}-instant window | decision median (ms) "
        "| decision max (ms) | paper (ms) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for label, entry in summary["planners"].items():
        base = label.split(":")[0]
        paper = PAPER_PROCESSING_MS.get(base)
        ratio = entry.get("ratio_to_exhaustive")
        window = entry.get("min_window_ratio_to_exhaustive")
        median, worst = entry["decision_ms_median"], entry["decision_ms_max"]
        lines.append(
            f"| {label} | {entry['mean_sum_rate_bps'] / 1e6:.1f} | "
            f"{'' if ratio is None else f'{ratio:.4f}'} | "
            f"{'' if window is None else f'{window:.4f}'} | "
            f"{'' if median is None else f'{median:.3f}'} | "
            f"{'' if worst is None else f'{worst:.3f}'} | {'' if paper is None else f'{paper:g}'} |"
        )
    return "\n".join(lines) + "\n"
