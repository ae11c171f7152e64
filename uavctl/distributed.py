"""Ray for `uavctl eval --workers N [--address]` (and the Ray start-up `uavctl sweep` shares).

Which planners are split over the horizon: every `PerInstantPlanner` of the registry
(`exhaustive`, `local`, `kmeans`, …). Their expensive part, `decide` (the joint search / the
clustering), depends only on the UE snapshot and the instant, not on where the UAVs were. Only
the cheap `assign` — matching the chosen positions to the UAVs by minimal travel — needs the
previous positions. So the workers run `decide` for chunks of the horizon, and the driver then
runs the ordinary serial loop (`evaluation.run_planner`) with a planner that replays those
decisions through the original planner's `assign`; sum rates, tracks and serving BSs are
bit-identical to the serial run. Decision times are the worker's compute time plus the driver's
assignment time.

Not split: every other planner (`dqn:*`: its input is the previous position, a chain; `fixed`,
`off`) runs whole as one Ray task, in parallel with everything else.

Ray is an optional extra: `pip install 'uavctl[ray]'`. On a cluster (`--address`), every node
needs uavctl installed and the scenario / bundle paths readable.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from uavctl.planners.base import FloatArray, PerInstantPlanner, Planner, PlanningContext

RAY_INSTALL_HINT = "pip install 'uavctl[ray]'"
# workers run one numba thread each: N workers on N cores, not N × cores threads
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class RayMissingError(RuntimeError):
    pass


def require_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RayMissingError(f"this needs Ray, an optional extra: {RAY_INSTALL_HINT}") from None
    return ray


def init_ray(address: str | None = None, num_cpus: int | None = None) -> Any:
    """Connect to `address` (an existing cluster) or start a local Ray with `num_cpus` CPUs."""
    ray = require_ray()
    if ray.is_initialized():
        return ray
    runtime_env = {"env_vars": dict(WORKER_ENV)}
    # workers import uavctl from where the driver does (an editable checkout, or site-packages)
    repo_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    pythonpath = os.pathsep.join(p for p in (repo_root, os.environ.get("PYTHONPATH")) if p)
    runtime_env["env_vars"]["PYTHONPATH"] = pythonpath
    kwargs: dict[str, Any] = {
        "runtime_env": runtime_env,
        "include_dashboard": False,
        "logging_level": "ERROR",
        "log_to_driver": False,
    }
    if address:
        ray.init(address=address, **kwargs)
    else:
        ray.init(num_cpus=num_cpus, **kwargs)
    return ray


def is_split(spec: str) -> bool:
    """Whether the horizon of `spec` splits: its planner decides per instant (no history)."""
    from uavctl.planners.registry import lookup

    return lookup(spec).per_instant


def chunk_bounds(n_instants: int, n_chunks: int) -> list[tuple[int, int]]:
    """[start, stop) ranges covering 0..n_instants in `n_chunks` near-equal contiguous parts."""
    n_chunks = max(1, min(n_chunks, n_instants))
    edges = np.linspace(0, n_instants, n_chunks + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges) if b > a]


def decide_chunk(
    spec: str, scenario: Any, trajectory: FloatArray, start: int, stop: int
) -> list[tuple[FloatArray, float]]:
    """`decide` of a per-instant planner for instants [start, stop): (targets (M, 2), seconds)."""
    from uavctl.planners import make_planner, planning_context

    context = planning_context(scenario)
    planner = make_planner(spec, context, scenario)
    if not isinstance(planner, PerInstantPlanner):
        raise TypeError(f"planner {spec!r} does not decide per instant; it cannot be split")
    out: list[tuple[FloatArray, float]] = []
    for t in range(start, stop):
        t0 = time.perf_counter()
        targets = np.asarray(planner.decide(trajectory[t], t), dtype=np.float64)
        out.append((targets, time.perf_counter() - t0))
    return out


class ReplayPlanner(Planner):
    """Replays precomputed `decide` results; `assign`s them with the original planner's code."""

    def __init__(
        self, original: PerInstantPlanner, context: PlanningContext, decisions: dict[int, Any]
    ) -> None:
        super().__init__(context)
        self.original = original
        self.decisions = decisions
        self.transmits = original.transmits

    def reset(self, initial_uav_xy_m: FloatArray) -> None:
        self.original.reset(initial_uav_xy_m)

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        return self.original.assign(self.decisions[instant], uav_xy_m)


def _run_whole(
    spec: str, scenario: Any, trajectory: FloatArray, initial: FloatArray, fading_seed: int
) -> Any:
    from uavctl.evaluation import run_planner
    from uavctl.planners import planning_context

    context = planning_context(scenario)
    return run_planner(spec, scenario, context, trajectory, initial, fading_seed)


def run_evaluation_distributed(
    scenario: Any,
    planner_specs: Sequence[str],
    instants: int | None = None,
    seed: int | None = None,
    workers: int = 2,
    address: str | None = None,
    chunks_per_worker: int = 2,
    progress: Callable[[str], None] | None = None,
) -> Any:
    """`run_evaluation` with the work spread over `workers` Ray workers; same result."""
    from uavctl.evaluation import EvaluationResult, channel_seeds, run_planner
    from uavctl.planners import initial_uav_positions, make_planner, planning_context

    if workers < 1:
        raise ValueError(f"--workers must be ≥ 1, got {workers}")
    ray = init_ray(address, num_cpus=None if address else workers)
    n_t = instants or scenario.instants
    if n_t < 1:
        raise ValueError(f"--instants must be ≥ 1, got {n_t}")
    walk_seed, fading_seed = channel_seeds(scenario, seed)
    trajectory = scenario.ue_trajectory(n_t, walk_seed)
    context = planning_context(scenario)
    # fail on a bad spec or bundle before starting anything remote
    planners = {spec: make_planner(spec, context, scenario) for spec in planner_specs}
    initial = initial_uav_positions(context, trajectory[0])
    traj_ref = ray.put(trajectory)
    scen_ref = ray.put(scenario)

    decide = ray.remote(num_cpus=1)(decide_chunk)
    whole = ray.remote(num_cpus=1)(_run_whole)
    split_specs = [s for s in planner_specs if is_split(s)]
    chained_specs = [s for s in planner_specs if not is_split(s)]
    # one job list so that chunks of all planners and the chained planners share the workers
    jobs: list[tuple[Any, tuple]] = []
    for spec in chained_specs:
        jobs.append((whole, (spec, scen_ref, traj_ref, initial, fading_seed)))
    bounds = chunk_bounds(n_t, workers * chunks_per_worker)
    for spec in split_specs:
        for a, b in bounds:
            jobs.append((decide, (spec, scen_ref, traj_ref, a, b)))
    if progress:
        progress(f"{len(jobs)} Ray tasks on {workers} workers")
    refs_in_order = _bounded_jobs(ray, jobs, workers)

    chained = dict(zip(chained_specs, refs_in_order[: len(chained_specs)], strict=True))
    chunk_results = refs_in_order[len(chained_specs) :]
    traces = []
    per_spec = len(bounds)
    for spec in planner_specs:
        if spec in chained:
            traces.append(chained[spec])
            continue
        k = split_specs.index(spec)
        decisions: dict[int, Any] = {}
        worker_s = np.zeros(n_t)
        for (a, _b), part in zip(
            bounds, chunk_results[k * per_spec : (k + 1) * per_spec], strict=True
        ):
            for i, (payload, secs) in enumerate(part):
                decisions[a + i] = payload
                worker_s[a + i] = secs
        original = planners[spec]
        assert isinstance(original, PerInstantPlanner)  # is_split(spec)
        replay = ReplayPlanner(original, context, decisions)
        trace = run_planner(
            spec, scenario, context, trajectory, initial, fading_seed, planner=replay
        )
        trace.decision_s = trace.decision_s + worker_s
        traces.append(trace)
    return EvaluationResult(scenario, n_t, walk_seed, fading_seed, trajectory, initial, traces)


def _bounded_jobs(ray: Any, jobs: list[tuple[Any, tuple]], max_in_flight: int) -> list[Any]:
    """Run `fn.remote(*args)` for every (fn, args) job, ≤ `max_in_flight` at once; in job order."""
    results: list[Any] = [None] * len(jobs)
    pending: dict[Any, int] = {}
    next_job = 0
    while next_job < len(jobs) or pending:
        while next_job < len(jobs) and len(pending) < max_in_flight:
            fn, job_args = jobs[next_job]
            pending[fn.remote(*job_args)] = next_job
            next_job += 1
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            results[pending.pop(ref)] = ray.get(ref)
    return results
