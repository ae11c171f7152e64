"""Checks on a run directory before `uavctl replay` re-scores it.

`check_run` refuses what cannot be replayed faithfully (format, files, scenario hashes, table
columns and instants); `run_completeness` says whether the run was cut short (killed, stopped or
aborted: how many of how many instants, what is missing), which `uavctl replay` reports with its
own exit status while it still re-scores the complete instants.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.recording import (
    EVENTS_JSONL,
    INSTANTS_CSV,
    READABLE_FORMAT_VERSIONS,
    RUN_JSON,
    SCENARIO_COPY,
    SUMMARY_JSON,
    TLOG,
    UE_NPY,
    RunRecord,
    csv_columns,
    load_run,
    sha256_file,
)
from uavctl.scenario import Scenario, load_scenario

REQUIRED_FILES = (RUN_JSON, SCENARIO_COPY, INSTANTS_CSV)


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
class Incompleteness:
    """A run that was cut short: what it holds and what is missing."""

    instants_done: int
    instants_requested: int
    missing: list[str] = field(default_factory=list)
    reason: str | None = None  # from summary.json when the controller could still write it

    def __str__(self) -> str:
        text = (
            f"run incomplete: {self.instants_done} of {self.instants_requested} instants "
            f"recorded; missing: {', '.join(self.missing)}"
        )
        return text + (f" (stopped: {self.reason})" if self.reason else "")

    def to_json(self) -> dict[str, Any]:
        return {
            "instants_done": self.instants_done,
            "instants_requested": self.instants_requested,
            "missing": self.missing,
            "reason": self.reason,
        }


def run_completeness(record: RunRecord) -> Incompleteness | None:
    """None for a finished run; else how many instants of how many, and what is missing."""
    requested = int(record.run["ue"]["horizon_instants"])
    done = len(record.rows)
    summary = record.summary
    missing: list[str] = []
    if done < requested:
        first, last = done, requested - 1
        missing.append(f"instant {first}" if first == last else f"instants {first}–{last}")
    if summary is None:
        missing.append(f"{SUMMARY_JSON} (the controller did not finish: killed?)")
    for name in (UE_NPY, EVENTS_JSONL, TLOG):
        if not (record.path / name).exists():
            missing.append(name)
    completed = summary is not None and bool(summary.get("completed")) and done == requested
    if completed and not missing:
        return None
    reason = None if summary is None else summary.get("reason")
    if not missing:
        missing.append("nothing on disk, but summary.json says completed = false")
    return Incompleteness(done, requested, missing, reason)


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
    if version not in READABLE_FORMAT_VERSIONS:
        readable = ", ".join(str(v) for v in READABLE_FORMAT_VERSIONS)
        raise ReplayError(
            f"{root / RUN_JSON}: format_version = {version!r}; this uavctl reads versions "
            f"{readable}"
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
    expected = csv_columns(int(run["n_uavs"]), int(run["n_bs"]), int(version))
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
