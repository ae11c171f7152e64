"""The `kmeans-fast` planner's clustering (`kmeans_screened`: k-means++ seedings screened by a few
of scikit-learn's Lloyd iterations, the best ones converged): seeded, finds clear clusters, and
stays close to the 8 full scikit-learn restarts of `kmeans` on fixed cases (inertia on
scenarios/large.toml snapshots, sum rate on a paper walk); with keep ≥ inits it is plain
restarts run to convergence."""

from __future__ import annotations

import numpy as np
import pytest

from uavctl.planners import make_planner, planning_context
from uavctl.planners.simple import (
    kmeans,
    kmeans_plusplus_2d,
    kmeans_screened,
    kmeans_seed,
)
from uavctl.scenario import load_scenario


def _inertia(points: np.ndarray, centres: np.ndarray) -> float:
    return float(np.min(((points[:, None, :] - centres[None]) ** 2).sum(axis=2), axis=1).sum())


def test_finds_separated_clusters_is_seeded_and_refuses_nothing() -> None:
    rng = np.random.default_rng(5)
    truth = np.array([[100.0, 100.0], [900.0, 150.0], [500.0, 800.0], [150.0, 700.0]])
    pts = np.concatenate([c + rng.normal(0, 20, (200, 2)) for c in truth])
    centres = kmeans_screened(pts, 4, random_state=3)
    assert centres.shape == (4, 2)
    assert np.all(np.linalg.norm(truth[:, None] - centres[None], axis=2).min(axis=1) < 5.0)
    np.testing.assert_array_equal(centres, kmeans_screened(pts, 4, random_state=3))
    with pytest.raises(ValueError, match="at least one point"):
        kmeans_screened(np.zeros((0, 2)), 2, 0)
    with pytest.raises(ValueError, match="inits and keep"):
        kmeans_screened(pts, 4, 0, inits=0)
    np.testing.assert_array_equal(kmeans_screened(truth[:2], 3, 0), truth[[0, 1, 0]])


def test_without_screening_every_seeding_converges() -> None:
    # keep ≥ inits (e.g. kmeans-fast:1): plain restarts, not cut at the screening's 5 iterations
    ue = load_scenario("scenarios/large.toml").ue_trajectory(2, 9101)[1]
    converged = kmeans_screened(ue, 16, 11, inits=1)
    cut = kmeans_screened(ue, 16, 11, inits=1, max_iter=5)
    assert _inertia(ue, converged) < _inertia(ue, cut)


def test_kmeans_plusplus_seeds_are_distinct_data_points_spread_by_d2() -> None:
    rng = np.random.default_rng(1)
    truth = np.array([[0.0, 0.0], [1000.0, 0.0], [0.0, 1000.0], [1000.0, 1000.0]])
    pts = np.concatenate([c + rng.normal(0, 10, (250, 2)) for c in truth])
    seeds = kmeans_plusplus_2d(pts, 4, np.random.default_rng(7))
    # every seed is one of the points, and D² sampling puts one in each far-apart cluster
    assert all(np.any(np.all(pts == s, axis=1)) for s in seeds)
    owner = np.linalg.norm(seeds[:, None] - truth[None], axis=2).argmin(axis=1)
    assert sorted(owner.tolist()) == [0, 1, 2, 3]
    again = kmeans_plusplus_2d(pts, 4, np.random.default_rng(7))
    np.testing.assert_array_equal(seeds, again)


def test_close_to_eight_full_scikit_learn_restarts_on_large_snapshots() -> None:
    scenario = load_scenario("scenarios/large.toml")  # 16 UAVs, 5000 UEs
    ue = scenario.ue_trajectory(4, 9101)
    ratios = []
    for t in range(1, 4):
        seed = kmeans_seed(0, t)
        full = _inertia(ue[t], kmeans(ue[t], scenario.n_uavs, seed, restarts=8))
        screened = _inertia(ue[t], kmeans_screened(ue[t], scenario.n_uavs, seed))
        ratios.append(screened / full)
    # measured: 1.0007, 1.0023, 0.9975 (over 30 instants in bench/kmeans.py: mean 1.0019)
    assert np.mean(ratios) < 1.002
    assert max(ratios) < 1.01


def test_fast_planner_sum_rate_close_to_kmeans_on_a_fixed_paper_walk() -> None:
    from uavctl.evaluation import run_planner
    from uavctl.planners.base import PerInstantPlanner

    scenario = load_scenario("scenarios/paper.toml")
    context = planning_context(scenario)
    trajectory = scenario.ue_trajectory(30, 9101)
    w = scenario.width_m
    initial = np.array([[0.25 * w, 0.25 * w], [0.75 * w, 0.25 * w], [0.25 * w, 0.75 * w],
                        [0.75 * w, 0.75 * w]])[: scenario.n_uavs]  # fmt: skip

    class EightFullRestarts(PerInstantPlanner):  # `kmeans` as written out in ca8665e
        name = "kmeans-sklearn8"

        def decide(self, ue_xy_m: np.ndarray, instant: int) -> np.ndarray:
            centres = kmeans(ue_xy_m, self.context.n_uavs, kmeans_seed(0, instant), 8)
            return self.context.clamp_to_area(centres)

    rates = {}
    kmeans_planner = make_planner("kmeans", context, scenario)
    for name, planner in (
        ("old", EightFullRestarts(context)),
        ("kmeans", kmeans_planner),
        ("new", make_planner("kmeans-fast", context, scenario)),
    ):
        trace = run_planner("kmeans", scenario, context, trajectory, initial, 9101, planner=planner)
        rates[name] = trace.mean_sum_rate_bps
    assert rates["kmeans"] == rates["old"]  # `kmeans` itself is unchanged
    # measured 1.0015 of it over 3 paper walks x 200 instants (bench/kmeans.py); 0.4-0.6 % below
    # at 16 UAVs, where it is meant to be used for its speed
    assert rates["new"] >= 0.995 * rates["old"], rates
