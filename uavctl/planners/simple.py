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
from uavctl.planners.registry import int_argument, register_planner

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
# `kmeans-fast` (kmeans_screened): each of the INITS seedings gets KMEANS_SCREEN_ITERS Lloyd
# iterations, the KMEANS_KEEP lowest-inertia ones then converge. bench/kmeans.py against 8 full
# restarts at 16 UAVs / 5000 UEs: ~3x less CPU, mean sum rate 0.4-0.6 % lower (it follows the
# restarts' convergence more than the inertia, which is within 0.2 %).
KMEANS_SCREEN_ITERS = 5
KMEANS_KEEP = 2
KMEANS_MAX_ITER = 100
# `kmeans:INITS` at most: each initialisation is one more full k-means run at every instant
# (the default 8 costs ~37 ms an instant at 16 UAVs / 5000 UEs, docs/scale.md), so 100 is ~12×
# that; more only spends time on a sum rate that stopped improving
KMEANS_MAX_INITS = 100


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


def kmeans_plusplus_2d(points: FloatArray, k: int, rng: np.random.Generator) -> FloatArray:
    """Greedy k-means++ seeding (Arthur & Vassilvitskii; scikit-learn's `kmeans_plusplus`: each
    centre is the best of 2 + ln k candidates drawn with probability ∝ D²) → (k, 2).

    Written out for 2-D points: scikit-learn's generic version spends ~3.7 ms of validation
    and checked cumulative sums on 5000 points and 16 centres, this one ~0.3 ms."""
    n = len(points)
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    trials = 2 + int(np.log(k))
    centres = np.empty((k, 2))
    first = int(rng.integers(n))
    centres[0] = points[first]
    d2 = (x - x[first]) ** 2 + (y - y[first]) ** 2
    potential = float(d2.sum())
    for c in range(1, k):
        candidates = np.cumsum(d2).searchsorted(rng.uniform(size=trials) * potential)
        np.minimum(candidates, n - 1, out=candidates)
        dx = x - x[candidates, None]
        dy = y - y[candidates, None]
        dc = dx * dx
        dc += dy * dy
        np.minimum(dc, d2, out=dc)
        potentials = dc.sum(axis=1)
        best = int(potentials.argmin())
        centres[c] = points[candidates[best]]
        d2 = dc[best]
        potential = float(potentials[best])
    return centres


def _lloyd(
    points: FloatArray, centres: FloatArray, max_iter: int, tol: float, tol_abs: float
) -> tuple[float, FloatArray]:
    """(inertia, centres) after Lloyd iterations from `centres` (scikit-learn's own Lloyd loop,
    one thread, stopping when the centres move less than `tol_abs` = `tol` × the points'
    variance, in squared distance)."""
    try:
        from sklearn.cluster._kmeans import _kmeans_single_lloyd
    except ImportError:  # pragma: no cover - a scikit-learn that moved its private Lloyd loop
        from sklearn.cluster import KMeans

        model = KMeans(len(centres), init=centres, n_init=1, max_iter=max_iter, tol=tol)
        model.fit(points)
        return float(model.inertia_), np.asarray(model.cluster_centers_, dtype=np.float64)
    weights = np.ones(len(points))
    _, inertia, out, _ = _kmeans_single_lloyd(
        points, weights, centres, max_iter=max_iter, tol=tol_abs, n_threads=1
    )
    return float(inertia), np.asarray(out, dtype=np.float64)


def kmeans_screened(
    points: FloatArray,
    k: int,
    random_state: int,
    inits: int = KMEANS_INITS,
    screen_iters: int = KMEANS_SCREEN_ITERS,
    keep: int = KMEANS_KEEP,
    max_iter: int = KMEANS_MAX_ITER,
    tol: float = KMEANS_TOL,
) -> FloatArray:
    """K-means (k-means++ seeding, Lloyd's iterations by scikit-learn) → (k, 2) centres.

    `inits` k-means++ seedings, each drawn from a random quarter of the points (≥ 20 k) and
    given `screen_iters` Lloyd iterations on all of them; the `keep` with the lowest inertia
    then iterate to convergence and the lowest inertia wins. Most of a full restart's
    iterations go to slowly settling runs that lose anyway; this spends them on the likely
    winners (about a third of 8 full restarts' time at the same sum rate, bench/kmeans.py).
    Deterministic in `random_state`; `tol` is relative to the points' variance as in
    scikit-learn, computed on points centred at their mean (scikit-learn centres them too).
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) == 0:
        raise ValueError("k-means needs at least one point")
    if inits < 1 or keep < 1:
        raise ValueError(f"k-means: inits and keep must be ≥ 1, got {inits} and {keep}")
    if len(pts) < k:  # fewer points than clusters: every point is a centre, the rest repeat
        return pts[np.arange(k) % len(pts)].copy()
    rng = np.random.default_rng([random_state, KMEANS_SEED_SALT])
    mean = pts.mean(axis=0)
    centred = np.ascontiguousarray(pts - mean)
    tol_abs = float(np.var(centred, axis=0).mean()) * tol
    n = len(centred)
    seed_size = min(n, max(n // 4, 20 * k))
    with _threadpools().limit(limits=1):
        # keep ≥ inits: no screening, every seeding converges (plain restarts)
        first_iters = min(screen_iters, max_iter) if keep < inits else max_iter
        runs = []
        for _ in range(inits):
            sample = centred if seed_size == n else centred[rng.choice(n, seed_size, replace=False)]
            seeds = kmeans_plusplus_2d(sample, k, rng)
            runs.append(_lloyd(centred, seeds, first_iters, tol, tol_abs))
        if first_iters < max_iter:
            runs.sort(key=lambda run: run[0])
            runs = [_lloyd(centred, c, max_iter, tol, tol_abs) for _, c in runs[:keep]]
    best = min(runs, key=lambda run: run[0])[1]
    return best + mean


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
    spec_name = "kmeans"

    def __init__(
        self, context: PlanningContext, seed: int = 0, restarts: int = KMEANS_INITS
    ) -> None:
        super().__init__(context)
        if restarts < 1:
            raise ValueError(f"{self.spec_name}: need ≥ 1 initialisation, got {restarts}")
        self.seed = seed
        self.restarts = restarts
        # one-time costs now (imports ~1 s, first fit), not inside the first instant of a flight
        self._cluster(np.array([[0.0, 0.0], [1.0, 1.0]]), 1, 0, 1)

    @staticmethod
    def _cluster(points: FloatArray, k: int, random_state: int, restarts: int) -> FloatArray:
        return kmeans(points, k, random_state, restarts)

    @classmethod
    def from_spec(
        cls, context: PlanningContext, scenario: Scenario | None, argument: str | None
    ) -> KMeansPlanner:
        if argument is None:
            return cls(context)
        inits = int_argument(argument, 1, KMEANS_MAX_INITS)
        if inits is None:
            raise ValueError(
                f"{cls.spec_name}:{argument}: INITS must be an integer in 1 … {KMEANS_MAX_INITS}"
                f" (k-means++ initialisations per instant, each a full k-means run; default "
                f"{KMEANS_INITS}), e.g. {cls.spec_name}:4"
            )
        return cls(context, restarts=inits)

    def decide(self, ue_xy_m: FloatArray, instant: int) -> FloatArray:
        ue = np.asarray(ue_xy_m, dtype=np.float64)
        centres = self._cluster(
            ue, self.context.n_uavs, kmeans_seed(self.seed, instant), self.restarts
        )
        return self.context.clamp_to_area(centres)


@register_planner(
    "kmeans-fast",
    "K-means with screened restarts (INITS k-means++ seedings, 8, 5 Lloyd iterations each, the "
    "best 2 converge): ~3x faster than kmeans, ~0.5 % lower sum rate at 16 UAVs",
    argument="INITS",
)
class FastKMeansPlanner(KMeansPlanner):
    """`kmeans` for large fleets inside a flight's instant: `kmeans_screened` instead of full
    restarts (bench/kmeans.py measures both side by side)."""

    name = "kmeans-fast"
    spec_name = "kmeans-fast"

    @staticmethod
    def _cluster(points: FloatArray, k: int, random_state: int, restarts: int) -> FloatArray:
        return kmeans_screened(points, k, random_state, inits=restarts)
