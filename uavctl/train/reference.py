"""Positions the training needs from the exhaustive search: the optimum at t = 0, cached.

The paper starts every episode at the positions that are optimal at t = 0 (Section IV-A). The
exhaustive planner (`uavctl.planners.exhaustive`) computes them; it is slow in pure numpy (~tens
of seconds to minutes for the paper case), so the answer is cached per scenario content hash in
this process and on disk (`~/.cache/uavctl/initial_<hash>.json`, `uavctl.resources.cache_dir`),
and stored in every bundle's `policy.json` so that the runtime never recomputes it.
"""

from __future__ import annotations

import itertools
import json
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from uavctl.netmodel.network import CandidateScorer, Network
from uavctl.resources import cache_dir

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

CACHE_DIR = cache_dir()  # per user, not the working folder (uavctl.resources)
_memo: dict[str, NDArray[np.float64]] = {}


def exhaustive_grid_optimum(
    network: Network, ue_xy_m: NDArray[np.float64], candidates_xy_m: NDArray[np.float64], m: int
) -> NDArray[np.float64]:
    """Joint optimum over unordered m-subsets of the candidates (mean channel), chunked.

    Fallback for when `uavctl.planners.exhaustive` is not available; same definition.
    """
    scorer = CandidateScorer(network, ue_xy_m, candidates_xy_m)
    best, best_cfg = -np.inf, None
    combos = itertools.combinations(range(len(candidates_xy_m)), m)
    while True:
        chunk = np.array(list(itertools.islice(combos, 65536)), dtype=np.intp)
        if len(chunk) == 0:
            break
        scores = scorer.score(chunk)
        k = int(np.argmax(scores))
        if scores[k] > best:
            best, best_cfg = float(scores[k]), chunk[k]
    assert best_cfg is not None
    return np.asarray(candidates_xy_m, dtype=np.float64)[best_cfg]


def initial_positions(scenario: Scenario, use_disk_cache: bool = True) -> NDArray[np.float64]:
    """(M, 2) UAV positions optimal at t = 0 for the scenario's UE start (cached)."""
    key = scenario.content_hash
    if key in _memo:
        return _memo[key].copy()
    cache_file = CACHE_DIR / f"initial_{key[:16]}.json"
    if use_disk_cache and cache_file.is_file():
        data = json.loads(cache_file.read_text())
        if data.get("content_hash") == key:
            _memo[key] = np.asarray(data["initial_uav_xy_m"], dtype=np.float64)
            return _memo[key].copy()
    from uavctl.planners import planning_context

    context = planning_context(scenario)
    ue0 = scenario.ue_trajectory(instants=2)[0]
    try:
        from uavctl.planners import initial_uav_positions

        pos = np.asarray(initial_uav_positions(context, ue0), dtype=np.float64)
    except ImportError:  # exhaustive planner not there yet: same search, done here
        pos = exhaustive_grid_optimum(
            context.network, ue0, context.grid_candidates_xy_m(), context.n_uavs
        )
    _memo[key] = pos
    if use_disk_cache:
        cache_file.parent.mkdir(parents=True, exist_ok=True)
        cache_file.write_text(
            json.dumps({"content_hash": key, "initial_uav_xy_m": pos.tolist()}, indent=1)
        )
    return pos.copy()


def best_response_search(
    scorer: CandidateScorer, starts: list[NDArray[np.intp]], max_sweeps: int = 10
) -> tuple[NDArray[np.intp], float]:
    """Iterated best response on the grid: each UAV in turn takes its best candidate with the
    others held, until no UAV can improve; best over the starts → (indices (M,), sum rate)."""
    n_cand = scorer.n_candidates
    best_cfg, best = starts[0], -np.inf
    for start in starts:
        cfg = np.array(start, dtype=np.intp)
        current = float(scorer.score(cfg[None])[0])
        for _ in range(max_sweeps):
            improved = False
            for j in range(len(cfg)):
                trial = np.repeat(cfg[None], n_cand, axis=0)
                trial[:, j] = np.arange(n_cand)
                scores = scorer.score(trial)
                k = int(np.argmax(scores))
                if scores[k] > current * (1 + 1e-12):
                    cfg, current, improved = trial[k], float(scores[k]), True
            if not improved:
                break
        if current > best:
            best_cfg, best = cfg, current
    return best_cfg, best


class GridSearchReference:
    """Stand-in for the exhaustive planner while it is too slow to run over whole horizons.

    Same candidates (the G×G grid) and objective (mean channel), searched by iterated best
    response from several starts (last instant's answer, the t = 0 optimum, k-means snapped to
    the grid, two random). Checked against the true exhaustive optimum in tests/bench where it
    can be afforded; it can only be ≤ the exhaustive optimum.
    """

    name = "gridsearch"

    def __init__(self, context: Any, seed: int = 0) -> None:
        self.context = context
        self.candidates = context.grid_candidates_xy_m()
        self.rng = np.random.default_rng([seed, 0x5EA])
        self._last: NDArray[np.intp] | None = None

    def _snap(self, xy: NDArray[np.float64]) -> NDArray[np.intp]:
        d = np.linalg.norm(xy[:, None, :] - self.candidates[None], axis=2)
        idx = np.argmin(d, axis=1)
        # duplicates are fine for the scorer; the search moves them apart if that pays
        return idx.astype(np.intp)

    def reset(self, initial_uav_xy_m: NDArray[np.float64]) -> None:
        self._t0 = self._snap(np.asarray(initial_uav_xy_m, dtype=np.float64))
        self._last = self._t0

    def plan(
        self, ue_xy_m: NDArray[np.float64], uav_xy_m: NDArray[np.float64], instant: int
    ) -> NDArray[np.float64]:
        from uavctl.planners.simple import kmeans

        scorer = CandidateScorer(self.context.network, ue_xy_m, self.candidates)
        m = self.context.n_uavs
        km = kmeans(np.asarray(ue_xy_m, float), m, self.rng, restarts=2)
        starts = [self._last if self._last is not None else self._t0, self._t0, self._snap(km)]
        starts += [self.rng.choice(len(self.candidates), m, replace=False) for _ in range(2)]
        cfg, _ = best_response_search(scorer, starts)
        self._last = cfg
        from uavctl.planners.simple import match_to_current

        return match_to_current(np.asarray(uav_xy_m, float)[:, :2], self.candidates[cfg])


class GreedyStepPlanner:
    """Diagnostic: each UAV in turn takes the one-step move (of the five) with the best mean-
    channel sum rate. What a movement policy with perfect one-step foresight reaches."""

    name = "greedy-step"

    def __init__(self, context: Any) -> None:
        self.context = context

    def reset(self, initial_uav_xy_m: NDArray[np.float64]) -> None:
        pass

    def plan(
        self, ue_xy_m: NDArray[np.float64], uav_xy_m: NDArray[np.float64], instant: int
    ) -> NDArray[np.float64]:
        from uavctl.netmodel.mobility import MOVES
        from uavctl.netmodel.network import sum_rate_batch

        pos = np.array(uav_xy_m, dtype=np.float64)[:, :2]
        for j in range(len(pos)):
            trial = np.repeat(pos[None], len(MOVES), axis=0)
            trial[:, j] = self.context.clamp_to_area(pos[j] + MOVES * self.context.step_m)
            pos = trial[int(np.argmax(sum_rate_batch(self.context.network, ue_xy_m, trial)))]
        return pos


class ExhaustiveTrackingPlanner:
    """Movement-constrained ceiling: follow the exhaustive optimum with the five moves only.

    Every `stride` instants the exhaustive planner (`uavctl.planners.exhaustive`, exact, ~0.5–1 s
    per decision for the paper case) gives the optimal grid positions for the current UE
    snapshot; they are the targets until the next update. Every instant the targets are assigned
    to the UAVs by least total travel (from where the UAVs are now) and each UAV takes the one
    move of the five (one step of `step_m`) that brings it closest to its target (stay when it is
    there). So it is the exhaustive planner under the DQN's movement limit: what a movement
    policy with a perfect, but myopic, target oracle reaches. `stride` > 1 is a cheaper stand-in
    (stale targets for up to stride − 1 instants), so it is a lower estimate of stride 1.

    `uavctl.train.evaluate --planner tracking:K` runs it (K = stride).
    """

    name = "exhaustive-tracking"

    def __init__(self, context: Any, stride: int = 1) -> None:
        from uavctl.planners.exhaustive import ExhaustivePlanner

        self.context = context
        self.stride = max(1, int(stride))
        self.exhaustive = ExhaustivePlanner(context)
        self._targets: NDArray[np.float64] | None = None

    def reset(self, initial_uav_xy_m: NDArray[np.float64]) -> None:
        self._targets = None

    def plan(
        self, ue_xy_m: NDArray[np.float64], uav_xy_m: NDArray[np.float64], instant: int
    ) -> NDArray[np.float64]:
        from uavctl.netmodel.mobility import MOVES
        from uavctl.planners.simple import match_to_current

        pos = np.array(uav_xy_m, dtype=np.float64)[:, :2]
        if self._targets is None or instant % self.stride == 0:
            self._targets = np.asarray(self.exhaustive.plan(ue_xy_m, pos, instant), float)[:, :2]
        targets = match_to_current(pos, self._targets)
        step = MOVES * self.context.step_m  # (5, 2)
        trial = self.context.clamp_to_area(pos[:, None, :] + step[None, :, :])  # (M, 5, 2)
        dist = np.linalg.norm(trial - targets[:, None, :], axis=2)
        return trial[np.arange(len(pos)), np.argmin(dist, axis=1)]
