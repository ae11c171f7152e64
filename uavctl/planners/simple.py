"""Baseline planners of the paper: fixed positions and K-means; and `off` (ground network only)."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

import numpy as np

from uavctl.planners.base import (
    FloatArray,
    PerInstantPlanner,
    Planner,
    PlanningContext,
    assign_min_travel,
)
from uavctl.planners.registry import register_planner

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

# salt of the per-instant K-means seed: the clustering at instant t is the same wherever it runs
KMEANS_SEED_SALT = 0x4B4D
# KMeans convergence tolerance: scikit-learn's default (1e-4) stops ~0.3 % above the inertia
# that 1e-5 reaches on scenarios/large.toml, for about the same time (bench/kmeans.py)
KMEANS_TOL = 1e-5
# k-means++ initialisations per instant: with 4, the sum rate on scenarios/large.toml (16 UAVs)
# is ~0.4 % below the hand-written 8-restart K-means it replaces; with 8 it is the same
# (bench/kmeans.py). `kmeans:4` trades that for half the time.
KMEANS_INITS = 8


@register_planner("off", "UAVs do not transmit: the ground network alone (what the UAVs add)")
class OffPlanner(Planner):
    """The UAVs do not transmit: the ground network alone, the reference for what UAVs add."""

    name = "off"
    transmits = False

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        return np.array(uav_xy_m, dtype=np.float64)


@register_planner("fixed", "UAVs stay at the positions optimal at t = 0 (the paper's baseline)")
class FixedPlanner(Planner):
    """The UAVs stay where they started: the positions optimal at t = 0 (the paper's baseline)."""

    name = "fixed"

    def __init__(self, context: PlanningContext) -> None:
        super().__init__(context)
        self._positions: FloatArray | None = None

    def reset(self, initial_uav_xy_m: FloatArray) -> None:
        self._positions = np.array(initial_uav_xy_m, dtype=np.float64)

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        if self._positions is None:
            self._positions = np.array(uav_xy_m, dtype=np.float64)
        return self._positions.copy()


def kmeans_seed(seed: int, instant: int, salt: int = KMEANS_SEED_SALT) -> int:
    """A 32-bit `random_state` for the clustering at `instant` (independent per instant)."""
    return int(np.random.default_rng([seed, instant, salt]).integers(2**31 - 1))


@functools.cache
def _threadpools() -> Any:
    """One `ThreadpoolController` (it inspects the loaded libraries once: ~ms; `.limit` is µs)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def kmeans(
    points: FloatArray,
    k: int,
    random_state: int | np.random.Generator,
    restarts: int = 4,
    max_iter: int = 100,
    tol: float = KMEANS_TOL,
) -> FloatArray:
    """scikit-learn `KMeans` (k-means++ initialisation, best of `restarts` by inertia) → (k, 2).

    `random_state`: an int (fixed seed) or a Generator (one int is drawn from it). `tol`:
    convergence on the centre shift, relative to the points' variance. Runs on one
    thread: it is called once per instant inside a busy process, where an OpenMP pool on shared
    cores costs far more than it gains on a few thousand 2-D points.
    """
    from sklearn.cluster import KMeans

    pts = np.asarray(points, dtype=np.float64)
    if len(pts) == 0:
        raise ValueError("k-means needs at least one point")
    if isinstance(random_state, np.random.Generator):
        random_state = int(random_state.integers(2**31 - 1))
    if len(pts) < k:  # fewer points than clusters: every point is a centre, the rest repeat
        return pts[np.arange(k) % len(pts)].copy()
    with _threadpools().limit(limits=1, user_api="openmp"):
        model = KMeans(
            n_clusters=k, init="k-means++", n_init=restarts, max_iter=max_iter, tol=tol,
            random_state=random_state, algorithm="lloyd",
        ).fit(pts)  # fmt: skip
    return np.asarray(model.cluster_centers_, dtype=np.float64)


def match_to_current(current_xy_m: FloatArray, targets_xy_m: FloatArray) -> FloatArray:
    """Reorder `targets` so that UAV j gets the target that minimises total travel (exact)."""
    targets = np.asarray(targets_xy_m, dtype=np.float64)
    return targets[assign_min_travel(current_xy_m, targets)]


@register_planner(
    "kmeans",
    "K-means centres of the UEs every instant (scikit-learn; INITS k-means++ inits, 8)",
    argument="INITS",
)
class KMeansPlanner(PerInstantPlanner):
    """k = number of UAVs clustered on the UE positions at every instant (k-means++, restarts).

    Seeded per instant (`kmeans_seed`), so a decision depends only on the UEs and the instant.
    `kmeans:INITS` sets the number of k-means++ initialisations (best inertia kept).
    """

    name = "kmeans"

    def __init__(
        self, context: PlanningContext, seed: int = 0, restarts: int = KMEANS_INITS
    ) -> None:
        super().__init__(context)
        if restarts < 1:
            raise ValueError(f"kmeans: need ≥ 1 initialisation, got {restarts}")
        self.seed = seed
        self.restarts = restarts
        # one-time costs now (imports ~1 s, first fit), not inside the first instant of a flight
        kmeans(np.array([[0.0, 0.0], [1.0, 1.0]]), 1, 0, restarts=1)

    @classmethod
    def from_spec(
        cls, context: PlanningContext, scenario: Scenario | None, argument: str | None
    ) -> KMeansPlanner:
        if argument is None:
            return cls(context)
        if not (argument.isdigit() and int(argument) >= 1):
            raise ValueError(f"kmeans:{argument}: INITS must be an integer ≥ 1, e.g. kmeans:4")
        return cls(context, restarts=int(argument))

    def decide(self, ue_xy_m: FloatArray, instant: int) -> FloatArray:
        ue = np.asarray(ue_xy_m, dtype=np.float64)
        centres = kmeans(ue, self.context.n_uavs, kmeans_seed(self.seed, instant), self.restarts)
        return self.context.clamp_to_area(centres)
