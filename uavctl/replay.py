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

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uavctl import plotting
from uavctl.evaluation import EvaluationResult, PlannerTrace, run_planner, score_positions
from uavctl.io import atomic_write_json
from uavctl.recording import (
    INSTANTS_CSV,
    RUN_FORMAT_VERSION,
    RUN_JSON,
    SCENARIO_COPY,
    SUMMARY_JSON,
    UE_NPY,
    RunRecord,
    csv_columns,
    load_run,
    sha256_file,
)
from uavctl.scenario import Scenario, load_scenario

# The recorder writes floats with repr(), so a replay on the same code is bit-exact; the tolerance
# only absorbs a different but equivalent evaluation order (numba vs numpy, another BLAS).
SUM_RATE_REL_TOLERANCE = 1e-9
REQUIRED_FILES = (RUN_JSON, SCENARIO_COPY, INSTANTS_CSV)
TRACKS_DENSITY_PNG = "tracks_density.png"
TRACKING_ERROR_PNG = "tracking_error.png"
MS_PER_S = 1000.0


class ReplayError(ValueError):
    """A run directory or tlog that cannot be replayed (the message names file, field, value)."""


@dataclass
class Difference:
    """An instant whose recorded value is not what the network model gives now."""

    instant: int
    field: str
    recorded: float
    recomputed: float

    def to_json(self) -> dict[str, Any]:
        return {
            "instant": self.instant,
            "field": self.field,
            "recorded": self.recorded,
            "recomputed": self.recomputed,
        }

    def __str__(self) -> str:
        return (
            f"instant {self.instant}: {self.field} recorded {self.recorded!r}, "
            f"recomputed {self.recomputed!r}"
        )


@dataclass
class ReplayResult:
    """A replayed flight: the evaluation (flown trace first) and what did not reproduce."""

    evaluation: EvaluationResult
    source: str  # "run" or "tlog"
    differences: list[Difference] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    record: RunRecord | None = None
    vehicle_time_end_s: np.ndarray | None = None  # (T,) sample times (tlog replays)


# --- run directories ---------------------------------------------------------------------------


def check_run(path: str | Path) -> tuple[RunRecord, Scenario]:
    """Read a run directory and refuse one that cannot be replayed faithfully."""
    root = Path(path)
    if not root.is_dir():
        raise ReplayError(f"{root}: not a run directory")
    missing = [name for name in REQUIRED_FILES if not (root / name).exists()]
    if missing:
        raise ReplayError(f"{root}: incomplete run directory, missing {', '.join(missing)}")
    try:
        run = json.loads((root / RUN_JSON).read_text())
    except json.JSONDecodeError as exc:
        raise ReplayError(f"{root / RUN_JSON}: not valid JSON ({exc})") from exc
    version = run.get("format_version")
    if version != RUN_FORMAT_VERSION:
        raise ReplayError(
            f"{root / RUN_JSON}: format_version = {version!r}; this uavctl reads version "
            f"{RUN_FORMAT_VERSION}"
        )
    for key in ("scenario", "n_uavs", "n_bs", "ue", "fading", "initial_uav_xy_m"):
        if key not in run:
            raise ReplayError(f"{root / RUN_JSON}: field {key!r} missing")

    copy = root / SCENARIO_COPY
    meta = run["scenario"]
    file_sha = sha256_file(copy)
    if meta.get("file_sha256") not in (None, file_sha):
        raise ReplayError(
            f"{copy}: sha256 {file_sha[:16]}… does not match run.json scenario.file_sha256 = "
            f"{meta['file_sha256'][:16]}… (the scenario copy was changed after the run)"
        )
    scenario = load_scenario(copy)
    if scenario.content_hash != meta.get("content_hash"):
        raise ReplayError(
            f"{copy}: content hash {scenario.content_hash[:16]}… does not match run.json "
            f"scenario.content_hash = {str(meta.get('content_hash'))[:16]}…"
        )

    record = load_run(root)
    expected = csv_columns(int(run["n_uavs"]), int(run["n_bs"]))
    with open(root / INSTANTS_CSV, newline="") as fh:
        header = fh.readline().strip().split(",")
    absent = [c for c in expected if c not in header]
    if absent:
        raise ReplayError(f"{root / INSTANTS_CSV}: columns missing: {', '.join(absent[:6])}")
    if not record.rows:
        raise ReplayError(f"{root / INSTANTS_CSV}: no completed instants")
    numeric = [c for c in expected if not c.endswith(("_link", "_action"))]
    for i, row in enumerate(record.rows):
        for c in numeric:
            value = row[c]
            try:
                float(value) if value != "" else math.nan
            except ValueError:
                raise ReplayError(
                    f"{root / INSTANTS_CSV}: row {i + 1}, column {c}: {value!r} is not a number"
                ) from None
        if int(float(row["instant"])) != i:
            raise ReplayError(
                f"{root / INSTANTS_CSV}: row {i + 1}: instant = {row['instant']}, expected {i} "
                "(rows missing or reordered)"
            )
    if record.summary is not None:
        done = record.summary.get("instants_completed")
        if done is not None and int(done) != len(record.rows):
            raise ReplayError(
                f"{root / INSTANTS_CSV}: {len(record.rows)} complete rows, but "
                f"{SUMMARY_JSON} says instants_completed = {done} (truncated table)"
            )
    return record, scenario


def regenerate_ues(record: RunRecord, scenario: Scenario) -> np.ndarray:
    """(T_done, U, 2) UE positions from the seeds and horizon in run.json."""
    ue = record.run["ue"]
    trajectory = scenario.ue_trajectory(int(ue["horizon_instants"]), int(ue["walk_seed"]))
    return trajectory[: len(record.rows)]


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
    return ReplayResult(evaluation, "run", differences, notes, record)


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


@dataclass
class TlogTrack:
    """Vehicle positions sampled from a tlog at instant boundaries (scenario frame)."""

    sysids: list[int]  # UAV order
    xyz_m: np.ndarray  # (T, M, 3) at the end of each instant
    start_s: float  # reference vehicle time (time_boot_ms / 1000) at the start of instant 0
    vehicle_time_end_s: np.ndarray  # (T,) reference vehicle time of each sample
    source: str  # "local" (LOCAL_POSITION_NED + HOME_POSITION) or "global"
    start_xyz_m: np.ndarray  # (M, 3) at the start of instant 0


def track_from_tlog(
    tlog: str | Path,
    scenario: Scenario,
    instants: int | None = None,
    start_s: float | None = None,
    sysids: Sequence[int] | None = None,
    source: str = "auto",
) -> TlogTrack:
    """Sample every vehicle's position at t0 + (t+1)·instant_s in vehicle time.

    The clock is the first vehicle's `time_boot_ms` (as the controller's). When the clock first
    reaches a boundary, in log order, each vehicle's latest position is taken — what a controller
    reading the same stream would have seen. `source`: "local" = LOCAL_POSITION_NED mapped through
    the latest HOME_POSITION (what `uavctl run` scores), "global" = GLOBAL_POSITION_INT (AMSL
    altitude), "auto" = local where every vehicle sent HOME_POSITION, else global. Default t0: the
    first clock time at which every vehicle has a position.
    """
    from pymavlink import mavutil

    from uavctl.mavlink import HomePosition, ScenarioFrame

    path = Path(tlog)
    if not path.exists():
        raise ReplayError(f"{path}: no such tlog")
    msgs: list[Any] = []
    conn = mavutil.mavlink_connection(str(path))
    wanted = ["LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HOME_POSITION"]
    while True:
        msg = conn.recv_match(type=wanted)
        if msg is None:
            break
        msgs.append(msg)
    conn.close()
    with_position = sorted({m.get_srcSystem() for m in msgs if m.get_type() != "HOME_POSITION"})
    if sysids is None:
        sysids = with_position
    sysids = list(sysids)
    absent = [s for s in sysids if s not in with_position]
    if absent:
        raise ReplayError(f"{path}: no position messages from system id(s) {absent}")
    if len(sysids) != scenario.n_uavs:
        raise ReplayError(
            f"{path}: {len(sysids)} vehicles with positions (system ids {sysids}) but scenario "
            f"{scenario.name!r} has {scenario.n_uavs} UAVs; pick them with --sysid"
        )
    homes = {m.get_srcSystem() for m in msgs if m.get_type() == "HOME_POSITION"}
    if source == "auto":
        source = "local" if all(s in homes for s in sysids) else "global"
    if source not in ("local", "global"):
        raise ReplayError(f"position source {source!r}; known: auto, local, global")
    if source == "local" and not all(s in homes for s in sysids):
        raise ReplayError(
            f"{path}: no HOME_POSITION from system id(s) {[s for s in sysids if s not in homes]}"
            " (needed to place LOCAL_POSITION_NED); use --source global"
        )

    s = scenario
    frame = ScenarioFrame(s.origin.latitude_deg, s.origin.longitude_deg, s.origin.altitude_m)
    index = {sysid: j for j, sysid in enumerate(sysids)}
    position_type = "LOCAL_POSITION_NED" if source == "local" else "GLOBAL_POSITION_INT"
    vehicle_frames: dict[int, Any] = {}
    latest: list[tuple[float, float, float] | None] = [None] * len(sysids)
    instant_ms = s.instant_s * MS_PER_S
    t0_ms = None if start_s is None else start_s * MS_PER_S
    n_max = instants if instants is not None else s.instants
    samples: list[list[tuple[float, float, float]]] = []
    sample_ms: list[float] = []
    last_ref_ms: float | None = None
    start: list[tuple[float, float, float]] | None = None  # positions at t0
    for m in msgs:
        sysid = m.get_srcSystem()
        if sysid not in index:
            continue
        mtype = m.get_type()
        j = index[sysid]
        if mtype == "HOME_POSITION":
            home = HomePosition(
                m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3, m.x, m.y, m.z
            )
            vehicle_frames[sysid] = frame.vehicle_frame(home)
            continue
        if mtype == position_type:
            if source == "local":
                if sysid in vehicle_frames:
                    latest[j] = vehicle_frames[sysid].ned_to_xyz(m.x, m.y, m.z)
            else:
                latest[j] = frame.geodetic_to_xy(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)
        if j != 0:
            continue
        now_ms = float(m.time_boot_ms)  # both position messages carry the vehicle clock
        if last_ref_ms is not None and now_ms + 1000.0 < last_ref_ms:
            raise ReplayError(
                f"{path}: system id {sysid} restarted (time_boot_ms {last_ref_ms:.0f} → "
                f"{now_ms:.0f}); pass --sysid with a reference vehicle that did not"
            )
        last_ref_ms = now_ms
        if t0_ms is None and all(p is not None for p in latest):
            t0_ms = now_ms
        if t0_ms is None:
            continue
        if start is None and now_ms >= t0_ms and all(p is not None for p in latest):
            start = [p for p in latest if p is not None]
        while len(samples) < n_max and now_ms >= t0_ms + (len(samples) + 1) * instant_ms:
            if any(p is None for p in latest):
                raise ReplayError(
                    f"{path}: at vehicle time {now_ms / MS_PER_S:.3f} s not every vehicle has "
                    "reported a position; pass a later --start-s"
                )
            samples.append([p for p in latest if p is not None])
            sample_ms.append(now_ms)
        if len(samples) >= n_max:
            break
    if t0_ms is None:
        raise ReplayError(f"{path}: not every vehicle in {sysids} reported a position")
    if not samples:
        raise ReplayError(
            f"{path}: the log ends before the first instant is complete (start "
            f"{t0_ms / MS_PER_S:.3f} s, instant {s.instant_s:g} s)"
        )
    if instants is not None and len(samples) < instants:
        raise ReplayError(
            f"{path}: --instants {instants} asked, the log covers {len(samples)} from start "
            f"{t0_ms / MS_PER_S:.3f} s"
        )
    return TlogTrack(
        sysids,
        np.array(samples),
        t0_ms / MS_PER_S,
        np.array(sample_ms) / MS_PER_S,
        source,
        np.array(start if start is not None else samples[0]),
    )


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
        f"vehicle time {track.start_s:.3f} s"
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
