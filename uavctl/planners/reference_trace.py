"""The per-instant grid-exhaustive reference over a whole walk, cached in an explicit directory.

The exhaustive planner needs no history, so its trace on a (scenario, walk, fading, horizon) is a
pure function of those and is worth keeping: ~1 s per instant for the paper case (4 UAVs on the
10×10 grid), ~8 min for T = 500 on 2 cores. A cache file holds, per instant, the jointly optimal
grid positions, their mean-channel sum rate (what the planner decides on) and their sum rate with
the scenario's fading (what is reported), plus the keys it was computed for; a file whose keys do
not match is recomputed, never reused. Partial work is kept (`*.partial.json`, every 25 instants)
so an interrupted computation resumes where it stopped. Traces shipped in scenarios/references/
(for the checks that run in CI) are read before the cache.

    python -m uavctl.planners.reference_trace --scenario scenarios/paper.toml --walks 1 2 3 \
        --cache-dir ~/.cache/uavctl
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from uavctl.io import atomic_write_json
from uavctl.resources import _shipped_dir, cache_dir

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

DEFAULT_CACHE_DIR = cache_dir()  # per user (uavctl.resources), `--cache-dir` to choose
# traces shipped with the scenarios (small JSON; read first, never written by a run)
STORED_DIR = (
    _shipped_dir("scenarios") or Path(__file__).resolve().parent.parent.parent / "scenarios"
) / "references"
FORMAT = "uavctl-exhaustive-trace-2"  # 2: positions in canonical order (below)
CHECKPOINT_EVERY = 25


@dataclass(frozen=True)
class ReferenceTrace:
    """The grid exhaustive at every `stride`-th instant of one walk (stride 1: every instant)."""

    sum_rate_bps: np.ndarray  # (n,) with the scenario's fading
    mean_channel_bps: np.ndarray  # (n,) on the mean channel (the planner's objective)
    uav_xy_m: np.ndarray  # (n, M, 2) the optimal grid positions (unordered)
    path: Path | None = None
    stride: int = 1

    @property
    def instants(self) -> np.ndarray:
        """The instants the entries belong to: 0, stride, 2·stride, …"""
        return np.arange(len(self.sum_rate_bps)) * self.stride


def cache_path(
    scenario: Scenario,
    walk_seed: int,
    fading_seed: int,
    instants: int,
    cache_dir: Path,
    stride: int = 1,
) -> Path:
    suffix = "" if stride == 1 else f"_k{stride}"
    return Path(cache_dir) / (
        f"exhaustive_{scenario.content_hash[:16]}_w{walk_seed}_f{fading_seed}_T{instants}"
        f"{suffix}.json"
    )


def _keys(
    scenario: Scenario, walk_seed: int, fading_seed: int, instants: int, stride: int = 1
) -> dict:
    keys = {
        "format": FORMAT,
        "scenario": scenario.name,
        "scenario_hash": scenario.content_hash,
        "walk_seed": int(walk_seed),
        "fading_seed": int(fading_seed),
        "instants": int(instants),
        "grid_size": int(scenario.grid_size),
    }
    if stride != 1:
        keys["stride"] = int(stride)
    return keys


def _read(path: Path, keys: dict) -> dict | None:
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if any(doc.get(k) != v for k, v in keys.items()):
        return None
    if "stride" not in keys and doc.get("stride", 1) != 1:
        return None
    return doc


def canonical(uav_xy_m: np.ndarray) -> np.ndarray:
    """The optimal positions sorted by (x, y): the faded score depends on which UAV index sits
    where (fading is drawn per UE and BS index), and the optimum itself is an unordered set, so
    a fixed order keeps the trace independent of how the planner assigns targets to UAVs."""
    uav = np.asarray(uav_xy_m, dtype=np.float64)
    return uav[np.lexsort((uav[:, 1], uav[:, 0]))]


def upgrade_v1(path: Path, scenario: Scenario) -> Path:
    """Re-score a format-1 trace's positions in canonical order (no new exhaustive search)."""
    from uavctl.evaluation import score_positions

    doc = json.loads(Path(path).read_text())
    if doc.get("format") != "uavctl-exhaustive-trace-1":
        raise ValueError(f"{path}: not a format-1 exhaustive trace")
    if doc["scenario_hash"] != scenario.content_hash:
        raise ValueError(f"{path}: scenario_hash differs from {scenario.name}")
    stride = int(doc.get("stride", 1))
    traj = scenario.ue_trajectory(doc["instants"], doc["walk_seed"])
    network = scenario.network()
    positions = [canonical(np.asarray(p)) for p in doc["uav_xy_m"]]
    doc["uav_xy_m"] = [p.tolist() for p in positions]
    doc["sum_rate_bps"] = [
        float(score_positions(network, traj[k * stride], p, k * stride, doc["fading_seed"],
                              scenario.fading)[0])
        for k, p in enumerate(positions)
    ]  # fmt: skip
    doc["format"] = FORMAT
    atomic_write_json(path, doc)
    return Path(path)


def _trace(doc: dict, path: Path | None, stride: int, every: int = 1) -> ReferenceTrace:
    return ReferenceTrace(
        np.asarray(doc["sum_rate_bps"], dtype=np.float64)[::every],
        np.asarray(doc["mean_channel_bps"], dtype=np.float64)[::every],
        np.asarray(doc["uav_xy_m"], dtype=np.float64)[::every],
        path,
        stride,
    )


def exhaustive_trace(
    scenario: Scenario,
    walk_seed: int,
    fading_seed: int | None = None,
    instants: int | None = None,
    cache_dir: str | Path | None = DEFAULT_CACHE_DIR,
    trajectory: np.ndarray | None = None,
    progress: bool = False,
    stride: int = 1,
) -> ReferenceTrace:
    """The grid exhaustive's trace on a walk (cached in `cache_dir`; None: no cache).

    `stride` k > 1: only instants 0, k, 2k, … (the exhaustive has no history, so a subsample
    is exact where it is taken; taken from a full trace when one is stored or cached).
    `trajectory`: the walk's UE positions when the caller has them (must be the scenario's walk
    `walk_seed`, it is not regenerated); `fading_seed` defaults to `walk_seed` (the protocol of
    `uavctl.train.evaluate`: a seed replaces both).
    """
    from uavctl.evaluation import score_positions
    from uavctl.netmodel.network import sum_rate
    from uavctl.planners import planning_context
    from uavctl.planners.exhaustive import ExhaustivePlanner

    n_t = int(instants or scenario.instants)
    stride = int(stride)
    if stride < 1:
        raise ValueError(f"stride must be ≥ 1, got {stride}")
    fading_seed = walk_seed if fading_seed is None else int(fading_seed)
    keys = _keys(scenario, walk_seed, fading_seed, n_t, stride)
    folders = [STORED_DIR] + ([] if cache_dir is None else [Path(cache_dir)])
    for folder in folders:  # a full trace holds every subsample
        found = _full_trace(scenario, walk_seed, fading_seed, n_t, folder, stride)
        if found is not None:
            return found
        if stride != 1:
            sub = cache_path(scenario, walk_seed, fading_seed, n_t, folder, stride)
            doc = _read(sub, keys)
            if doc is not None:
                return _trace(doc, sub, stride)
    path = (
        None
        if cache_dir is None
        else cache_path(scenario, walk_seed, fading_seed, n_t, Path(cache_dir), stride)
    )
    partial = None if path is None else path.with_suffix(".partial.json")
    done = (_read(partial, keys) if partial is not None else None) or {
        **keys,
        "sum_rate_bps": [],
        "mean_channel_bps": [],
        "uav_xy_m": [],
    }
    traj = scenario.ue_trajectory(n_t, walk_seed) if trajectory is None else trajectory
    if len(traj) < n_t:
        raise ValueError(f"trajectory has {len(traj)} instants, need {n_t}")
    context = planning_context(scenario)
    network = context.network
    planner = ExhaustivePlanner(context)
    start = time.perf_counter()
    todo = list(range(0, n_t, stride))
    for k in range(len(done["sum_rate_bps"]), len(todo)):
        t = todo[k]
        uav = canonical(np.asarray(planner.plan(traj[t], np.zeros((scenario.n_uavs, 2)), t)))
        faded, _ = score_positions(network, traj[t], uav, t, fading_seed, scenario.fading)
        done["sum_rate_bps"].append(float(faded))
        done["mean_channel_bps"].append(float(sum_rate(network, traj[t], uav)))
        done["uav_xy_m"].append(uav.tolist())
        if partial is not None and (k + 1) % CHECKPOINT_EVERY == 0 and k + 1 < len(todo):
            atomic_write_json(partial, done)
        if progress and (k + 1) % CHECKPOINT_EVERY == 0:
            print(
                f"exhaustive {scenario.name} walk {walk_seed}: {k + 1}/{len(todo)} decisions "
                f"(stride {stride}, {time.perf_counter() - start:.0f} s)",
                file=sys.stderr,
                flush=True,
            )
    if path is not None:
        atomic_write_json(path, done)
        if partial is not None:
            partial.unlink(missing_ok=True)
    return _trace(done, path, stride)


def stored_exhaustive_trace(
    scenario: Scenario, seed: int, instants: int, stride: int = 1
) -> ReferenceTrace | None:
    """The shipped exhaustive trace of walk = fading seed `seed` (scenarios/references/), every
    `stride`-th instant, or None where none is shipped; never computed."""
    return _full_trace(scenario, seed, seed, instants, STORED_DIR, stride)


def _full_trace(
    scenario: Scenario, walk_seed: int, fading_seed: int, instants: int, folder: Path, stride: int
) -> ReferenceTrace | None:
    """The every-instant trace kept in `folder`, taken every `stride`-th instant, or None."""
    full = cache_path(scenario, walk_seed, fading_seed, instants, folder)
    doc = _read(full, _keys(scenario, walk_seed, fading_seed, instants))
    return None if doc is None else _trace(doc, full, stride, stride)


STORABLE_PLANNERS = ("kmeans", "gridsearch", "fixed")


def stored_trace_path(label: str, scenario: Scenario, seed: int, instants: int) -> Path:
    """Where a planner's shipped trace (walk = fading = seed) lives in scenarios/references/."""
    return STORED_DIR / f"trace_{label}_{scenario.content_hash[:16]}_s{seed}_T{instants}.json"


def read_stored_trace(
    label: str, scenario: Scenario, seed: int, instants: int
) -> np.ndarray | None:
    """A shipped planner trace (sum rate per instant with fading), or None if there is none."""
    path = stored_trace_path(label, scenario, seed, instants)
    doc = _read(path, {"planner": label, "scenario_hash": scenario.content_hash,
                       "seed": int(seed), "instants": int(instants)})  # fmt: skip
    return None if doc is None else np.asarray(doc["sum_rate_bps"], dtype=np.float64)


def measure_planner_trace(label: str, scenario: Scenario, seed: int, instants: int) -> np.ndarray:
    """The planner's sum rate per instant, measured now (`uavctl.train.evaluate` protocol)."""
    from uavctl.planners import make_planner, planning_context
    from uavctl.train.evaluate import run_trace
    from uavctl.train.reference import GridSearchReference, initial_positions

    context = planning_context(scenario)
    planner = (
        GridSearchReference(context, seed)
        if label == "gridsearch"
        else make_planner(label, context, scenario)
    )
    trajectory = scenario.ue_trajectory(instants, seed)
    return run_trace(planner, scenario, trajectory, initial_positions(scenario), seed)[
        "sum_rate_bps"
    ]


def store_planner_trace(label: str, scenario: Scenario, seed: int, instants: int) -> Path:
    if label not in STORABLE_PLANNERS:
        raise ValueError(f"can store traces of {', '.join(STORABLE_PLANNERS)}, not {label!r}")
    rates = measure_planner_trace(label, scenario, seed, instants)
    path = stored_trace_path(label, scenario, seed, instants)
    atomic_write_json(
        path,
        {
            "planner": label,
            "scenario": scenario.name,
            "scenario_hash": scenario.content_hash,
            "seed": int(seed),
            "instants": int(instants),
            "command": [
                "python", "-m", "uavctl.planners.reference_trace", "--scenario",
                str(scenario.path), "--walks", str(seed), "--instants", str(instants),
                "--store", label,
            ],
            "sum_rate_bps": rates.tolist(),
        },
    )  # fmt: skip
    return path


def main(argv: list[str] | None = None) -> int:
    from uavctl.variants import load_variant

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--scenario", action="append", required=True, help="a file or variant:INDEX; repeatable"
    )
    parser.add_argument("--walks", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--instants", type=int, default=None)
    parser.add_argument("--cache-dir", default=str(DEFAULT_CACHE_DIR))
    parser.add_argument("--stride", type=int, default=1, help="exhaustive every k-th instant")
    parser.add_argument(
        "--store",
        action="append",
        default=[],
        choices=(*STORABLE_PLANNERS, "exhaustive"),
        help="write that planner's trace into scenarios/references/ (repeatable)",
    )
    ns = parser.parse_args(argv)
    for scenario_path in ns.scenario:
        scenario = load_variant(scenario_path)
        n_t = ns.instants or scenario.instants
        for walk in ns.walks:
            for label in ns.store:
                if label == "exhaustive":
                    ref = exhaustive_trace(
                        scenario, walk, None, n_t, STORED_DIR, progress=True, stride=ns.stride
                    )
                    print(f"stored {ref.path}")
                else:
                    print(f"stored {store_planner_trace(label, scenario, walk, n_t)}")
            if ns.store:
                continue
            ref = exhaustive_trace(
                scenario, walk, None, ns.instants, ns.cache_dir, progress=True, stride=ns.stride
            )
            print(
                f"{scenario.name} walk {walk}: mean {ref.sum_rate_bps.mean() / 1e6:.2f} Mbit/s "
                f"(faded), {ref.mean_channel_bps.mean() / 1e6:.2f} (mean channel) → {ref.path}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
