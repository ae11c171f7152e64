"""Replay a recorded flight (`uavctl replay`): re-score it and compare planners on its users.

Two inputs:

- a run directory written by `uavctl run` (`replay_run`): checked (format version, files, the
  scenario copy against the hashes in run.json, the table's columns and instants), then the sum
  rate of every instant is recomputed from the recorded *reported* positions and the recorded
  (else regenerated) UE positions with the run's fading seed, and compared with the recorded value;
- a `.tlog` alone (`track_from_tlog` + `replay_tlog`), e.g. a flight flown by other software:
  each vehicle's position is sampled at the instant boundaries in vehicle time (`time_boot_ms`)
  and scored against a scenario's UEs.

Either way other planners run offline (`uavctl.evaluation.run_planner`) on exactly the same UE
trajectory and fading draws, the flight is one more column, and the outputs are those of
`uavctl eval` plus `tracks_density.png` and (run directories) `tracking_error.png`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uavctl import plotting
from uavctl.evaluation import EvaluationResult, PlannerTrace, run_planner, score_positions
from uavctl.io import atomic_write_json
from uavctl.recording import UE_NPY, RunRecord
from uavctl.replay_checks import (
    Difference,
    Incompleteness,
    ReplayError,
    check_run,
    regenerate_ues,
    run_completeness,
)
from uavctl.scenario import Scenario
from uavctl.tlog_track import TlogTrack, track_from_tlog

__all__ = [
    "Difference",
    "Incompleteness",
    "ReplayError",
    "ReplayResult",
    "TlogTrack",
    "check_run",
    "replay_run",
    "replay_tlog",
    "track_from_tlog",
    "write_replay_outputs",
]

# The recorder writes floats with repr(), so a replay on the same code is bit-exact; the tolerance
# only absorbs a different but equivalent evaluation order (numba vs numpy, another BLAS).
SUM_RATE_REL_TOLERANCE = 1e-9
TRACKS_DENSITY_PNG = "tracks_density.png"
TRACKING_ERROR_PNG = "tracking_error.png"
MS_PER_S = 1000.0


@dataclass
class ReplayResult:
    """A replayed flight: the evaluation (flown trace first) and what did not reproduce."""

    evaluation: EvaluationResult
    source: str  # "run" or "tlog"
    differences: list[Difference] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    record: RunRecord | None = None
    vehicle_time_end_s: np.ndarray | None = None  # (T,) sample times (tlog replays)
    incomplete: Incompleteness | None = None  # the run was cut short (run replays)


# --- run directories ---------------------------------------------------------------------------


def replay_run(
    path: str | Path,
    planner_specs: Sequence[str] = (),
    on_instant: Callable[[], None] | None = None,
) -> ReplayResult:
    """Re-score a run directory and run `planner_specs` on the same UEs and fading."""
    record, scenario = check_run(path)
    notes: list[str] = []
    regenerated = regenerate_ues(record, scenario)
    n_t = len(record.rows)
    ue_xy = regenerated
    if record.ue_xy_m is None:
        notes.append(f"{UE_NPY} missing: UE positions regenerated from the seeds in run.json")
    elif record.ue_xy_m.shape[1:] != regenerated.shape[1:] or len(record.ue_xy_m) < n_t:
        notes.append(
            f"{UE_NPY} has shape {record.ue_xy_m.shape}, expected ({n_t}, "
            f"{regenerated.shape[1]}, 2): UE positions regenerated from the seeds in run.json"
        )
    else:
        ue_xy = np.asarray(record.ue_xy_m[:n_t], dtype=np.float64)
        bad = [t for t in range(n_t) if not np.array_equal(ue_xy[t], regenerated[t])]
        if bad:
            notes.append(
                f"{UE_NPY}: recorded UE positions differ from the regenerated ones at instants "
                f"{bad[:10]}; the recorded ones are used"
            )

    network = scenario.network()
    fading = record.run["fading"]
    fading_seed, fading_model = int(fading["seed"]), str(fading["model"])
    reported = record.positions()  # (T, M, 3): real heights count
    recorded_rate = record.column("sum_rate_bps")
    n_bs = int(record.run["n_bs"])
    rates = np.empty(n_t)
    serving = np.empty((n_t, ue_xy.shape[1]), dtype=np.int16)
    differences: list[Difference] = []
    for t in range(n_t):
        rates[t], serving[t] = score_positions(
            network, ue_xy[t], reported[t], t, fading_seed, fading_model
        )
        if not math.isclose(recorded_rate[t], rates[t], rel_tol=SUM_RATE_REL_TOLERANCE):
            differences.append(Difference(t, "sum_rate_bps", recorded_rate[t], float(rates[t])))
        served = serving[t][serving[t] >= 0].astype(np.int64)  # −1: unserved (no GBS)
        per_bs = np.bincount(served, minlength=n_bs)
        for k in range(n_bs):
            recorded_k = float(record.rows[t][f"bs{k}_ues"])
            if recorded_k != per_bs[k]:
                differences.append(Difference(t, f"bs{k}_ues", recorded_k, float(per_bs[k])))

    label = "flown:" + str(record.run.get("planner", {}).get("label", "planner"))
    flown = PlannerTrace(
        label, rates, np.full(n_t, np.nan), reported[:, :, :2].copy(), serving, transmits=True
    )
    initial = np.asarray(record.run["initial_uav_xy_m"], dtype=np.float64)
    alternatives = _run_alternatives(
        planner_specs, scenario, ue_xy, initial, fading_seed, on_instant
    )
    traces = [flown, *alternatives]
    evaluation = EvaluationResult(
        scenario, n_t, int(record.run["ue"]["walk_seed"]), fading_seed, ue_xy, initial, traces
    )
    incomplete = run_completeness(record)
    return ReplayResult(evaluation, "run", differences, notes, record, incomplete=incomplete)


def _run_alternatives(
    specs: Sequence[str],
    scenario: Scenario,
    ue_xy: np.ndarray,
    initial_xy_m: np.ndarray,
    fading_seed: int,
    on_instant: Callable[[], None] | None,
) -> list[PlannerTrace]:
    if not specs:
        return []
    from uavctl.planners import planning_context

    context = planning_context(scenario)
    return [
        run_planner(spec, scenario, context, ue_xy, initial_xy_m, fading_seed, on_instant)
        for spec in specs
    ]


# --- tlogs -------------------------------------------------------------------------------------


def replay_tlog(
    tlog: str | Path,
    scenario: Scenario,
    planner_specs: Sequence[str] = (),
    instants: int | None = None,
    start_s: float | None = None,
    sysids: Sequence[int] | None = None,
    source: str = "auto",
    on_instant: Callable[[], None] | None = None,
) -> ReplayResult:
    """Score a tlog's flight against a scenario's UEs and fading; run planners beside it."""
    from uavctl.evaluation import channel_seeds

    track = track_from_tlog(tlog, scenario, instants, start_s, sysids, source)
    n_t = len(track.xyz_m)
    walk_seed, fading_seed = channel_seeds(scenario, None)
    ue_xy = scenario.ue_trajectory(n_t, walk_seed)
    network = scenario.network()
    rates = np.empty(n_t)
    serving = np.empty((n_t, ue_xy.shape[1]), dtype=np.int16)
    for t in range(n_t):
        rates[t], serving[t] = score_positions(
            network, ue_xy[t], track.xyz_m[t], t, fading_seed, scenario.fading
        )
    flown = PlannerTrace("tlog", rates, np.full(n_t, np.nan), track.xyz_m[:, :, :2].copy(), serving)
    # alternatives start where the logged flight was at the start of instant 0
    initial = track.start_xyz_m[:, :2].copy()
    alternatives = _run_alternatives(
        planner_specs, scenario, ue_xy, initial, fading_seed, on_instant
    )
    traces = [flown, *alternatives]
    evaluation = EvaluationResult(scenario, n_t, walk_seed, fading_seed, ue_xy, initial, traces)
    messages = (
        "LOCAL_POSITION_NED + HOME_POSITION" if track.source == "local" else "GLOBAL_POSITION_INT"
    )
    notes = [
        f"positions from {messages}, "
        f"system ids {track.sysids} as UAVs 0..{len(track.sysids) - 1}, instant 0 starts at "
        f"vehicle time {track.start_s:.3f} s (from {track.alignment})"
    ]
    return ReplayResult(evaluation, "tlog", [], notes, None, track.vehicle_time_end_s)


# --- outputs -----------------------------------------------------------------------------------


def write_replay_outputs(result: ReplayResult, out_dir: str | Path) -> dict[str, Path]:
    """`uavctl eval`'s outputs for the replay, plus its own plots and summary fields."""
    from uavctl.evaluation import summary_dict, write_outputs

    out = Path(out_dir)
    paths = write_outputs(result.evaluation, out)
    summary = summary_dict(result.evaluation)
    flown = result.evaluation.traces[0]
    summary["replay"] = {
        "source": result.source,
        "run_dir": None if result.record is None else str(result.record.path),
        "flown": flown.label,
        "instants": result.evaluation.instants,
        "sum_rate_rel_tolerance": SUM_RATE_REL_TOLERANCE,
        "reproduced": not result.differences,
        "incomplete": None if result.incomplete is None else result.incomplete.to_json(),
        "differences": [d.to_json() for d in result.differences],
        "notes": result.notes,
    }
    if result.record is not None:
        rec = result.record
        summary["replay"]["recorded_mean_sum_rate_bps"] = float(np.mean(rec.column("sum_rate_bps")))
        errors = np.linalg.norm(rec.positions() - rec.positions("cmd"), axis=2)
        summary["replay"]["tracking_error_m"] = [
            {"mean": _finite_or_none(np.nanmean(e)), "max": _finite_or_none(np.nanmax(e))}
            for e in errors.T
        ]
    atomic_write_json(paths["summary"], summary)
    paths["tracks_density_png"] = out / TRACKS_DENSITY_PNG
    plotting.plot_tracks_density(result.evaluation, paths["tracks_density_png"])
    if result.record is not None:
        paths["tracking_error_png"] = out / TRACKING_ERROR_PNG
        plotting.plot_tracking_error(result.record, paths["tracking_error_png"])
    return paths


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None
