"""Baseline planners of the paper: fixed positions and K-means; and `off` (ground network only)."""

from __future__ import annotations

import numpy as np

from uavctl.planners.base import FloatArray, Planner, PlanningContext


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


class OffPlanner(Planner):
    """The UAVs do not transmit: the ground network alone, the reference for what UAVs add."""

    name = "off"
    transmits = False

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        return np.array(uav_xy_m, dtype=np.float64)


def kmeans(
    points: FloatArray, k: int, rng: np.random.Generator, restarts: int = 8, max_iter: int = 100
) -> FloatArray:
    """Lloyd's k-means with k-means++ initialisation; best of `restarts` by inertia → (k, 2)."""
    n = len(points)
    if n == 0:
        raise ValueError("k-means needs at least one point")
    best_centres: FloatArray | None = None
    best_inertia = np.inf
    for _ in range(restarts):
        centres = np.empty((k, points.shape[1]))
        centres[0] = points[rng.integers(n)]
        d2 = np.sum((points - centres[0]) ** 2, axis=1)
        for c in range(1, k):
            total = d2.sum()
            idx = rng.choice(n, p=d2 / total) if total > 0 else rng.integers(n)
            centres[c] = points[idx]
            d2 = np.minimum(d2, np.sum((points - centres[c]) ** 2, axis=1))
        for _ in range(max_iter):
            dist = np.sum((points[:, None, :] - centres[None]) ** 2, axis=2)
            label = np.argmin(dist, axis=1)
            new = centres.copy()
            for c in range(k):
                members = points[label == c]
                if len(members):
                    new[c] = members.mean(axis=0)
            if np.allclose(new, centres):
                centres = new
                break
            centres = new
        inertia = float(np.min(np.sum((points[:, None, :] - centres[None]) ** 2, axis=2), 1).sum())
        if inertia < best_inertia:
            best_inertia, best_centres = inertia, centres
    assert best_centres is not None
    return best_centres


def match_to_current(current_xy_m: FloatArray, targets_xy_m: FloatArray) -> FloatArray:
    """Reorder `targets` so that UAV j gets the target that minimises total travel (exact)."""
    from uavctl.planners.exhaustive import assign_min_travel

    targets = np.asarray(targets_xy_m, dtype=np.float64)
    return targets[assign_min_travel(current_xy_m, targets)]


class KMeansPlanner(Planner):
    """k = number of UAVs clustered on the UE positions at every instant (k-means++, restarts)."""

    name = "kmeans"

    def __init__(self, context: PlanningContext, seed: int = 0, restarts: int = 8) -> None:
        super().__init__(context)
        self.seed = seed
        self.restarts = restarts

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        rng = np.random.default_rng([self.seed, instant, 0x4B4D])
        centres = kmeans(np.asarray(ue_xy_m, float), self.context.n_uavs, rng, self.restarts)
        return match_to_current(np.asarray(uav_xy_m, float), self.context.clamp_to_area(centres))
