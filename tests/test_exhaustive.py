"""Exhaustive planner and the compiled scorer against brute force and the exact evaluator."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from uavctl.netmodel import _kernels
from uavctl.netmodel.network import (
    CandidateScorer,
    Network,
    RadioConfig,
    evaluate,
    sum_rate,
    sum_rate_batch,
)
from uavctl.planners.base import PlanningContext
from uavctl.planners.exhaustive import (
    ExhaustivePlanner,
    assign_min_travel,
    best_combination,
    optimal_positions,
)

AREA_M = 1000.0
GBS_CASES = {
    "one-gbs": np.array([[600.0, 450.0]]),
    "two-gbs": np.array([[300.0, 300.0], [800.0, 700.0]]),
    "no-gbs": np.zeros((0, 2)),
}
needs_numba = pytest.mark.skipif(not _kernels.HAVE_NUMBA, reason="numba not importable")


def grid(g: int, area_m: float = AREA_M) -> np.ndarray:
    c = (np.arange(g) + 0.5) * area_m / g
    gx, gy = np.meshgrid(c, c, indexing="xy")
    return np.stack([gx.ravel(), gy.ravel()], axis=-1)


def network(spectrum: str, gbs: str) -> Network:
    return Network(RadioConfig(spectrum=spectrum), GBS_CASES[gbs], 200.0)


def ues(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # a hot spot plus a uniform rest: placement matters and the UAV cells overlap
    hot = rng.uniform(0.0, 0.4 * AREA_M, (n - n // 4, 2))
    return np.concatenate([hot, rng.uniform(0.0, AREA_M, (n // 4, 2))])


def reference_sum_rate(net: Network, ue_xy: np.ndarray, uav_xy: np.ndarray) -> float:
    """`evaluate`'s sum rate (a UE no BS may serve gets rate 0)."""
    return evaluate(net, ue_xy, uav_xy).sum_rate_bps


@pytest.mark.parametrize("gbs", list(GBS_CASES))
@pytest.mark.parametrize("spectrum", ["shared", "split"])
def test_exhaustive_equals_ordered_brute_force(spectrum: str, gbs: str) -> None:
    net = network(spectrum, gbs)
    ue_xy, cand = ues(60, seed=3), grid(4)
    n_uavs = 3
    best_val, best_set = -np.inf, None
    for order in itertools.product(range(len(cand)), repeat=n_uavs):
        if len(set(order)) < n_uavs:  # two UAVs on one candidate: not a placement
            continue
        value = reference_sum_rate(net, ue_xy, cand[list(order)])
        if value > best_val * (1 + 1e-12):
            best_val, best_set = value, sorted(order)
    idx, score = best_combination(CandidateScorer(net, ue_xy, cand), n_uavs)
    assert list(idx) == best_set
    assert score == pytest.approx(best_val, rel=1e-9)


@pytest.mark.parametrize("gbs", list(GBS_CASES))
@pytest.mark.parametrize("spectrum", ["shared", "split"])
def test_backends_agree(spectrum: str, gbs: str) -> None:
    check_backends(CandidateScorer(network(spectrum, gbs), ues(80, seed=5), grid(5)), (1, 2, 3, 4))


@pytest.mark.parametrize(
    ("spectrum", "gbs", "n_uavs"), [("shared", "one-gbs", 5), ("split", "no-gbs", 6)]
)
def test_generic_many_uav_path_agrees(spectrum: str, gbs: str, n_uavs: int) -> None:
    scorer = CandidateScorer(network(spectrum, gbs), ues(50, seed=8), grid(4))
    check_backends(scorer, (n_uavs,))


def check_backends(scorer: CandidateScorer, uav_counts: tuple[int, ...]) -> None:
    for n_uavs in uav_counts:
        reference = best_combination(scorer, n_uavs, backend="scorer")
        runs = [
            best_combination(scorer, n_uavs, backend="numpy"),
            best_combination(scorer, n_uavs, backend="numpy", prune=False, chunk=53),
        ]
        if _kernels.HAVE_NUMBA:
            runs += [
                best_combination(scorer, n_uavs, backend="numba"),
                best_combination(scorer, n_uavs, backend="numba", prune=False, chunk=7),
            ]
        for idx, score in runs:
            assert list(idx) == list(reference[0]), n_uavs
            assert score == pytest.approx(reference[1], rel=1e-9)


@needs_numba
def test_numba_and_numpy_agree_on_a_bigger_grid() -> None:
    rng = np.random.default_rng(11)
    net = Network(RadioConfig(), np.array([[2500.0, 2500.0]]), 200.0)
    ue_xy = np.concatenate([rng.uniform(0, 2500, (180, 2)), rng.uniform(0, 5000, (20, 2))])
    scorer = CandidateScorer(net, ue_xy, grid(7, 5000.0))
    fast = best_combination(scorer, 4, backend="numba")
    slow = best_combination(scorer, 4, backend="numpy")
    assert list(fast[0]) == list(slow[0])
    assert fast[1] == pytest.approx(slow[1], rel=1e-9)
    assert fast[1] == pytest.approx(scorer.score(fast[0][None])[0], rel=1e-9)


@pytest.mark.parametrize("gbs", ["one-gbs", "two-gbs"])
@pytest.mark.parametrize("spectrum", ["shared", "split"])
def test_candidate_scorer_matches_sum_rate_batch(spectrum: str, gbs: str) -> None:
    net = network(spectrum, gbs)
    rng = np.random.default_rng(7)
    ue_xy, cand = ues(120, seed=9), grid(6)
    scorer = CandidateScorer(net, ue_xy, cand)
    for n_uavs in (0, 1, 2, 4, 6):
        rows = rng.integers(0, len(cand), (50, n_uavs))
        exact = sum_rate_batch(net, ue_xy, cand[rows].reshape(50, n_uavs, 2))
        np.testing.assert_allclose(scorer._score_numpy(rows), exact, rtol=1e-9)
        np.testing.assert_allclose(scorer.score(rows), exact, rtol=1e-9)
        if _kernels.HAVE_NUMBA:
            np.testing.assert_allclose(scorer._score_numba(rows), exact, rtol=1e-9)


def test_candidate_scorer_without_gbs_leaves_uncovered_ues_unserved() -> None:
    net = network("shared", "no-gbs")
    ue_xy, cand = ues(90, seed=2), grid(5)
    scorer = CandidateScorer(net, ue_xy, cand)
    rows = np.random.default_rng(4).integers(0, len(cand), (20, 3))
    expected = [reference_sum_rate(net, ue_xy, cand[r]) for r in rows]
    np.testing.assert_allclose(scorer.score(rows), expected, rtol=1e-9)
    np.testing.assert_allclose(scorer._score_numpy(rows), expected, rtol=1e-9)


def test_assign_min_travel_is_optimal() -> None:
    rng = np.random.default_rng(0)
    for m in range(1, 7):
        cur, tgt = rng.uniform(0, 100, (m, 2)), rng.uniform(0, 100, (m, 2))
        perm = assign_min_travel(cur, tgt)
        assert sorted(perm) == list(range(m))
        cost = np.linalg.norm(cur[:, None] - tgt[None], axis=2)
        best = min(cost[np.arange(m), list(p)].sum() for p in itertools.permutations(range(m)))
        assert cost[np.arange(m), perm].sum() == pytest.approx(best)


def test_planner_matches_positions_to_current_uavs() -> None:
    net = network("shared", "one-gbs")
    ctx = PlanningContext(net, AREA_M, AREA_M, n_uavs=3, step_m=50.0, instants=5, grid_size=4)
    ue_xy = ues(60, seed=3)
    best = optimal_positions(net, ue_xy, ctx.grid_candidates_xy_m(), 3)
    planner = ExhaustivePlanner(ctx)
    # UAVs already on the optimum, in a shuffled order: each keeps its own position
    current = best[[2, 0, 1]]
    np.testing.assert_array_equal(planner.plan(ue_xy, current, 0), current)
    assert planner.last_score_bps == pytest.approx(sum_rate(net, ue_xy, best), rel=1e-9)
    # from elsewhere: the optimal set, assigned with minimal total travel
    current = np.array([[900.0, 900.0], [10.0, 10.0], [500.0, 20.0]])
    out = planner.plan(ue_xy, current, 1)
    assert sorted(map(tuple, out)) == sorted(map(tuple, best))
    travel = np.linalg.norm(out - current, axis=1).sum()
    for perm in itertools.permutations(range(3)):
        assert travel <= np.linalg.norm(best[list(perm)] - current, axis=1).sum() + 1e-9


def test_no_ues_scores_zero() -> None:
    scorer = CandidateScorer(network("shared", "one-gbs"), np.zeros((0, 2)), grid(3))
    assert scorer.score(np.array([[1, 2, 3]]))[0] == 0.0
    for backend in ("auto", "numpy", "scorer"):
        idx, score = best_combination(scorer, 3, backend=backend)
        assert list(idx) == [0, 1, 2] and score == 0.0
