"""Run directory: what `uavctl run` writes, and a reader for it.

Layout of `runs/NAME/`::

    run.json         format version, scenario (path, sha256, content hash), planner + policy
                     metadata (sha256), vehicles, seeds + horizon that regenerate the UEs, frames
    scenario.toml    copy of the scenario file used
    policy.json      copy of the policy bundle's metadata (DQN planners only)
    instants.csv     one row per completed instant, flushed + fsynced instant by instant
    ue_xy_m.npy      (T_done, U, 2) UE positions of the completed instants (appended, fsynced)
    events.jsonl     link events (lost, returned, rejoined), take-off, stop; flushed per line
    traffic.tlog     every MAVLink message sent and received (`mavlogdump.py` reads it)
    summary.json     written at the end: completed or interrupted, means, setpoint rates
    sum_rate.png, tracks.png   (`uavctl.plotting.plot_run`)
    animation.mp4 (or .gif)    `uavctl demo`; `uavctl.plotting.animation`

A killed run leaves run.json, every completed row of instants.csv, events.jsonl and the tlog
readable; `load_run` tolerates a missing summary.json and a half-written last CSV line.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.io import atomic_write_json

# 2: per-UAV vehicle clock (boot_*_s) and setpoint echo columns; 3: the sequential stages'
# sum rates (sum_rate_before_moves_bps, uavN_sum_rate_after_move_bps)
RUN_FORMAT_VERSION = 3
READABLE_FORMAT_VERSIONS = (1, 2, 3)
RUN_JSON = "run.json"
SCENARIO_COPY = "scenario.toml"
POLICY_COPY = "policy.json"
INSTANTS_CSV = "instants.csv"
UE_NPY = "ue_xy_m.npy"
EVENTS_JSONL = "events.jsonl"
TLOG = "traffic.tlog"
SUMMARY_JSON = "summary.json"
SUM_RATE_PNG = "sum_rate.png"
TRACKS_PNG = "tracks.png"
XYZ = ("x", "y", "z")


def sha256_file(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def csv_columns(n_uavs: int, n_bs: int, format_version: int = RUN_FORMAT_VERSION) -> list[str]:
    """Column names of instants.csv for M UAVs and M + G base stations.

    Per UAV j: `start_*` = reported at the start of the instant (the planner's input), `*` =
    reported at its end (what the network model scores), `cmd_*` = the clamped setpoint,
    `plan_*` = the planner's output before clamping. Positions are scenario x (east), y (north),
    z (height above the origin), metres. `vehicle_time_*_s` is the controller's vehicle clock
    (elapsed since it started ticking); `boot_start_s` / `boot_end_s` are the vehicle's OWN clock
    (its `time_boot_ms`) at the start / end, which a third-party tlog of the flight also carries.
    `setpoint_rate_hz` is what the controller sent (wall Hz); `echo_rate_hz` what the vehicle
    echoed (POSITION_TARGET_LOCAL_NED messages per wall second, empty when it does not echo) and
    `echo_error_m` the distance of its last echoed target from the commanded one.
    `reward` is the paper's reward of UAV j's move when the UAVs move one after another
    (`uavctl.netmodel.reward.sequential_rewards`); from version 3 the stages' own sum rates
    are recorded too (`sum_rate_before_moves_bps`, then `uavN_sum_rate_after_move_bps` after
    UAV j's move), from which every reward of `REWARDS` is recomputed exactly.
    """
    cols = ["instant", "vehicle_time_start_s", "vehicle_time_end_s", "wall_time_s", "sum_rate_bps"]
    if format_version >= 3:
        cols.append("sum_rate_before_moves_bps")
    for j in range(n_uavs):
        p = f"uav{j}_"
        cols += [p + f"start_{a}_m" for a in XYZ]
        cols += [p + f"{a}_m" for a in XYZ]
        cols += [p + f"cmd_{a}_m" for a in XYZ]
        cols += [p + "plan_x_m", p + "plan_y_m"]
        cols += [p + "error_m", p + "action", p + "reward", p + "link", p + "setpoint_rate_hz"]
        if format_version >= 2:
            cols += [p + "echo_rate_hz", p + "echo_error_m", p + "boot_start_s", p + "boot_end_s"]
        if format_version >= 3:
            cols.append(p + "sum_rate_after_move_bps")
    cols += [f"bs{k}_ues" for k in range(n_bs)]
    return cols


def run_metadata(
    *,
    scenario: Any,
    scenario_path: Path,
    planner_spec: str,
    planner_label: str,
    policy_json: Path | None,
    n_bs: int,
    gbs_xy_m: list[list[float]],
    vehicles: list[str],
    flavour: str | None,
    signing: bool,
    horizon_instants: int,
    walk_seed: int,
    fading_seed: int,
    n_ues: int,
    altitude_band_m: list[float],
    max_step_m: float,
    altitude_m: float,
    initial_uav_xy_m: list[list[float]],
    initial_uav_xy_source: str,
    setpoint_rate_hz: float,
    extra: dict[str, Any],
) -> dict[str, Any]:
    """run.json's content (without the format version, which `write_metadata` adds)."""
    s = scenario
    policy: dict[str, Any] | None = None
    if policy_json is not None and policy_json.exists():
        policy = {"path": str(policy_json.parent), "policy_json_sha256": sha256_file(policy_json)}
    return {
        "created_unix_s": round(time.time(), 3),
        "scenario": {
            "name": s.name,
            "path": str(scenario_path),
            "file_sha256": sha256_file(scenario_path),
            "content_hash": s.content_hash,
            "width_m": s.width_m,
            "height_m": s.height_m,
            "instant_s": s.instant_s,
        },
        "planner": {"spec": planner_spec, "label": planner_label},
        "policy": policy,
        "n_uavs": s.n_uavs,
        "n_bs": n_bs,
        "gbs_xy_m": gbs_xy_m,
        "vehicles": vehicles,
        "flavour": flavour,
        "signing": signing,
        # what regenerates the UEs exactly: scenario.ue_trajectory(horizon, walk_seed)
        "ue": {
            "horizon_instants": horizon_instants,
            "walk_seed": walk_seed,
            "ue_init_seed": s.seeds.ue_init,
            "n_ues": n_ues,
        },
        "fading": {"model": s.fading, "seed": fading_seed},
        "limits": {
            "area_m": [0.0, s.width_m, 0.0, s.height_m],
            "altitude_band_m": altitude_band_m,
            "max_step_m": max_step_m,
        },
        "altitude_m": altitude_m,
        "initial_uav_xy_m": initial_uav_xy_m,
        "initial_uav_xy_source": initial_uav_xy_source,
        "setpoint_rate_hz": setpoint_rate_hz,
        **extra,
    }


class RunRecorder:
    """Writes one run directory. Every method leaves the directory readable if the process dies
    right after it returns."""

    def __init__(self, out_dir: str | Path, n_uavs: int, n_bs: int) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.n_uavs = n_uavs
        self.columns = csv_columns(n_uavs, n_bs)
        self._csv_fh = open(self.out_dir / INSTANTS_CSV, "w", newline="")  # noqa: SIM115
        self._csv = csv.DictWriter(self._csv_fh, fieldnames=self.columns)
        self._csv.writeheader()
        self._sync(self._csv_fh)
        self._events_fh = open(self.out_dir / EVENTS_JSONL, "a")  # noqa: SIM115
        self._ue_npy: AppendableNpy | None = None
        self.rows_written = 0

    @property
    def tlog_path(self) -> Path:
        return self.out_dir / TLOG

    @staticmethod
    def _sync(fh: Any) -> None:
        fh.flush()
        os.fsync(fh.fileno())

    def write_metadata(
        self, run: dict[str, Any], scenario_path: Path, policy_json: Path | None
    ) -> None:
        shutil.copyfile(scenario_path, self.out_dir / SCENARIO_COPY)
        if policy_json is not None and policy_json.exists():
            shutil.copyfile(policy_json, self.out_dir / POLICY_COPY)
        atomic_write_json(self.out_dir / RUN_JSON, {"format_version": RUN_FORMAT_VERSION, **run})

    def event(self, kind: str, **fields: Any) -> None:
        record = {"wall_time_unix_s": round(time.time(), 3), "event": kind, **fields}
        self._events_fh.write(json.dumps(record) + "\n")
        self._sync(self._events_fh)

    def write_instant(self, row: dict[str, Any], ue_xy_m: np.ndarray) -> None:
        """Append one instant: its CSV row (flushed + fsynced) and its UE positions."""
        self._csv.writerow(row)
        self._sync(self._csv_fh)
        ue = np.ascontiguousarray(ue_xy_m, dtype="<f8")
        if self._ue_npy is None:
            self._ue_npy = AppendableNpy(self.out_dir / UE_NPY, ue.shape)
        self._ue_npy.append(ue)
        self.rows_written += 1

    def finish(self, summary: dict[str, Any]) -> None:
        atomic_write_json(
            self.out_dir / SUMMARY_JSON, {"format_version": RUN_FORMAT_VERSION, **summary}
        )
        self.close()

    def close(self) -> None:
        for fh in (self._csv_fh, self._events_fh):
            if not fh.closed:
                fh.close()
        if self._ue_npy is not None:
            self._ue_npy.close()


_NPY_MAGIC = b"\x93NUMPY\x01\x00"


class AppendableNpy:
    """A `.npy` file of shape (n, *row_shape) that grows by one row at a time.

    Each append writes only the new row, then rewrites the fixed-size header with the new n and
    fsyncs, so the cost per instant is constant and a killed writer leaves a file that
    `numpy.load` reads with every completed row (at most one unannounced row trails the data).
    """

    # room for a row count of up to 12 digits without the header growing
    _HEADER_PAD_ROWS = 10**12 - 1

    def __init__(self, path: Path, row_shape: tuple[int, ...]) -> None:
        self.path = path
        self.row_shape = tuple(row_shape)
        self.rows = 0
        self._fh = open(path, "w+b")  # noqa: SIM115 - kept open for the run
        self._header_len = len(self._header(0))
        self._write_header()
        os.fsync(self._fh.fileno())

    def _header(self, rows: int) -> bytes:
        """NPY format 1.0 header, space-padded to one fixed length (a multiple of 64)."""
        text = repr({"descr": "<f8", "fortran_order": False, "shape": (rows, *self.row_shape)})
        longest = len(
            repr(
                {
                    "descr": "<f8",
                    "fortran_order": False,
                    "shape": (self._HEADER_PAD_ROWS, *self.row_shape),
                }
            )
        )
        prefix_len = len(_NPY_MAGIC) + 2  # magic + version, then the uint16 header length
        total = -(-(prefix_len + 2 + longest + 1) // 64) * 64
        body = text.ljust(total - prefix_len - 2 - 1) + "\n"
        return _NPY_MAGIC + struct.pack("<H", len(body)) + body.encode("latin1")

    def _write_header(self) -> None:
        self._fh.seek(0)
        self._fh.write(self._header(self.rows))

    def append(self, row: np.ndarray) -> None:
        if row.shape != self.row_shape:
            raise ValueError(f"{self.path}: row shape {row.shape}, expected {self.row_shape}")
        self._fh.seek(self._header_len + self.rows * row.nbytes)
        self._fh.write(row.tobytes())
        self.rows += 1
        self._write_header()
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


@dataclass
class RunRecord:
    """A run directory read back: metadata, per-instant table as arrays, UEs, summary."""

    path: Path
    run: dict[str, Any]
    rows: list[dict[str, str]]
    ue_xy_m: np.ndarray | None  # (T_done, U, 2)
    summary: dict[str, Any] | None
    events: list[dict[str, Any]]

    @property
    def n_uavs(self) -> int:
        return int(self.run["n_uavs"])

    @property
    def instants(self) -> np.ndarray:
        return np.array([int(r["instant"]) for r in self.rows], dtype=np.int64)

    def column(self, name: str) -> np.ndarray:
        return np.array([float(r[name]) if r[name] != "" else np.nan for r in self.rows])

    def positions(self, kind: str = "") -> np.ndarray:
        """(T, M, 3) positions: kind "" = reported at instant end, "start", "cmd"."""
        prefix = f"{kind}_" if kind else ""
        out = np.empty((len(self.rows), self.n_uavs, 3))
        for j in range(self.n_uavs):
            for a, axis in enumerate(XYZ):
                out[:, j, a] = self.column(f"uav{j}_{prefix}{axis}_m")
        return out


def load_run(path: str | Path) -> RunRecord:
    """Read a run directory (complete or killed mid-run)."""
    root = Path(path)
    run = json.loads((root / RUN_JSON).read_text())
    rows: list[dict[str, str]] = []
    with open(root / INSTANTS_CSV, newline="") as fh:
        reader = csv.DictReader(fh)
        columns = reader.fieldnames or []
        for row in reader:
            if None in row.values() or len(row) != len(columns):
                break  # a half-written last line of a killed run
            rows.append(row)
    ue = np.load(root / UE_NPY) if (root / UE_NPY).exists() else None
    summary_path = root / SUMMARY_JSON
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    events: list[dict[str, Any]] = []
    events_path = root / EVENTS_JSONL
    if events_path.exists():
        for line in events_path.read_text().splitlines():
            try:
                events.append(json.loads(line))
            except json.JSONDecodeError:
                break
    return RunRecord(root, run, rows, ue, summary, events)


def as_csv_value(value: Any) -> Any:
    """Floats with enough digits to recompute the network model exactly; NaN as empty."""
    if isinstance(value, float | np.floating):
        return "" if not np.isfinite(value) else repr(float(value))
    if isinstance(value, np.integer):
        return int(value)
    return value


def row_dict(columns: Sequence[str], values: dict[str, Any]) -> dict[str, Any]:
    return {c: as_csv_value(values.get(c, "")) for c in columns}
