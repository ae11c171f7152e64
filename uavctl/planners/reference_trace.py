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
        --cache-dir runs/cache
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

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

DEFAULT_CACHE_DIR = Path("runs/cache")
# traces shipped with the repository (small JSON; read first, never written by a run)
STORED_DIR = Path(__file__).resolve().parent.parent.parent / "scenarios" / "references"
FORMAT = "uavctl-exhaustive-trace-1"
CHECKPOINT_EVERY = 25


@dataclass(frozen=True)
class ReferenceTrace:
    """The grid exhaustive at every instant of one walk."""

    sum_rate_bps: np.ndarray  # (T,) with the scenario's fading
    mean_channel_bps: np.ndarray  # (T,) on the mean channel (the planner's objective)
    uav_xy_m: np.ndarray  # (T, M, 2) the optimal grid positions (unordered)
    path: Path | None = None


def cache_path(
    scenario: Scenario, walk_seed: int, fading_seed: int, instants: int, cache_dir: Path
) -> Path:
    return Path(cache_dir) / (
        f"exhaustive_{scenario.content_hash[:16]}_w{walk_seed}_f{fading_seed}_T{instants}.json"
    )


def _keys(scenario: Scenario, walk_seed: int, fading_seed: int, instants: int) -> dict:
    return {
        "format": FORMAT,
        "scenario": scenario.name,
        "scenario_hash": scenario.content_hash,
        "walk_seed": int(walk_seed),
        "fading_seed": int(fading_seed),
        "instants": int(instants),
        "grid_size": int(scenario.grid_size),
    }


def _read(path: Path, keys: dict) -> dict | None:
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if any(doc.get(k) != v for k, v in keys.items()):
        return None
    return doc


def exhaustive_trace(
    scenario: Scenario,
    walk_seed: int,
    fading_seed: int | None = None,
    instants: int | None = None,
    cache_dir: str | Path | None = DEFAULT_CACHE_DIR,
    trajectory: np.ndarray | None = None,
    progress: bool = False,
) -> ReferenceTrace:
    """The grid exhaustive's trace on a walk (cached in `cache_dir`; None: no cache).

    `trajectory`: the walk's UE positions when the caller has them (must be the scenario's walk
    `walk_seed`, it is not regenerated); `fading_seed` defaults to `walk_seed` (the protocol of
    `uavctl.train.evaluate`: a seed replaces both).
    """
    from uavctl.evaluation import score_positions
    from uavctl.netmodel.network import sum_rate
    from uavctl.planners import planning_context
    from uavctl.planners.exhaustive import ExhaustivePlanner

    n_t = int(instants or scenario.instants)
    fading_seed = walk_seed if fading_seed is None else int(fading_seed)
    keys = _keys(scenario, walk_seed, fading_seed, n_t)
    path = None if cache_dir is None else cache_path(scenario, walk_seed, fading_seed, n_t,
                                                      Path(cache_dir))  # fmt: skip
    stored = cache_path(scenario, walk_seed, fading_seed, n_t, STORED_DIR)
    for candidate in (stored, path):
        doc = None if candidate is None else _read(candidate, keys)
        if doc is not None:
            return ReferenceTrace(
                np.asarray(doc["sum_rate_bps"], dtype=np.float64),
                np.asarray(doc["mean_channel_bps"], dtype=np.float64),
                np.asarray(doc["uav_xy_m"], dtype=np.float64),
                candidate,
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
    for t in range(len(done["sum_rate_bps"]), n_t):
        uav = np.asarray(planner.plan(traj[t], np.zeros((scenario.n_uavs, 2)), t))
        faded, _ = score_positions(network, traj[t], uav, t, fading_seed, scenario.fading)
        done["sum_rate_bps"].append(float(faded))
        done["mean_channel_bps"].append(float(sum_rate(network, traj[t], uav)))
        done["uav_xy_m"].append(uav.tolist())
        if partial is not None and (t + 1) % CHECKPOINT_EVERY == 0 and t + 1 < n_t:
            atomic_write_json(partial, done)
        if progress and (t + 1) % CHECKPOINT_EVERY == 0:
            print(
                f"exhaustive {scenario.name} walk {walk_seed}: {t + 1}/{n_t} instants "
                f"({time.perf_counter() - start:.0f} s)",
                file=sys.stderr,
                flush=True,
            )
    if path is not None:
        atomic_write_json(path, done)
        if partial is not None:
            partial.unlink(missing_ok=True)
    return ReferenceTrace(
        np.asarray(done["sum_rate_bps"], dtype=np.float64),
        np.asarray(done["mean_channel_bps"], dtype=np.float64),
        np.asarray(done["uav_xy_m"], dtype=np.float64),
        path,
    )


def main(argv: list[str] | None = None) -> int:
    from uavctl.scenario import load_scenario

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", action="append", required=True, help="repeatable")
    parser.add_argument("--walks", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--instants", type=int, default=None)
    parser.add_argument("--cache-dir", default=str(DEFAULT_CACHE_DIR))
    ns = parser.parse_args(argv)
    for scenario_path in ns.scenario:
        scenario = load_scenario(scenario_path)
        for walk in ns.walks:
            ref = exhaustive_trace(scenario, walk, None, ns.instants, ns.cache_dir, progress=True)
            print(
                f"{scenario.name} walk {walk}: mean {ref.sum_rate_bps.mean() / 1e6:.2f} Mbit/s "
                f"(faded), {ref.mean_channel_bps.mean() / 1e6:.2f} (mean channel) → {ref.path}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
