"""`hill-climb`: the myopic one-step mover (a causal baseline for the learned policies)."""

from __future__ import annotations

import numpy as np
import pytest

from uavctl.netmodel import network
from uavctl.netmodel.mobility import MOVES
from uavctl.netmodel.network import MoveScorer, sum_rate, sum_rate_batch
from uavctl.planners import make_planner, planning_context
from uavctl.planners.hill_climb import STAY, HillClimbPlanner
from uavctl.train.evaluate import run_trace
from uavctl.train.reference import initial_positions

from .test_references import _check_causal_one_step, small_scenario


@pytest.fixture(scope="module")
def small():
    return small_scenario(time__instants=30)


def _sequential_best(ctx, ue, uav):
    """The rule by brute force: UAV j tries its five moves with 0..j−1 already moved, each
    layout scored afresh; a move only if it beats staying."""
    uav = np.array(uav, dtype=np.float64)
    for j in range(len(uav)):
        layouts = np.repeat(uav[None], len(MOVES), axis=0)
        layouts[:, j] = ctx.clamp_to_area(uav[j] + MOVES * ctx.step_m)
        rates = sum_rate_batch(ctx.network, ue, layouts)
        best = int(np.argmax(rates))
        if rates[best] > rates[STAY] * (1 + 1e-9):
            uav[j] = layouts[best, j]
    return uav


def test_each_uav_takes_its_best_move_in_turn_and_the_rate_never_falls(small):
    ctx = planning_context(small)
    walk = small.ue_trajectory(None, 5)
    planner = make_planner("hill-climb", ctx, small)
    assert isinstance(planner, HillClimbPlanner)
    rng = np.random.default_rng(3)
    for t in (0, 7, 19):
        uav = rng.uniform(0.0, small.width_m, size=(small.n_uavs, 2))
        got = planner.plan(walk[t], uav.copy(), t)
        np.testing.assert_allclose(got, _sequential_best(ctx, walk[t], uav), atol=1e-9)
        assert sum_rate(ctx.network, walk[t], got) >= sum_rate(ctx.network, walk[t], uav)
        actions = planner.chosen_actions()
        assert actions is not None
        np.testing.assert_allclose(got, ctx.clamp_to_area(uav + MOVES[actions] * ctx.step_m))


def test_hill_climb_moves_one_step_is_causal_and_beats_staying_put(small):
    mine, walk, init = _check_causal_one_step("hill-climb", small)
    ctx = planning_context(small)
    fixed = run_trace(make_planner("fixed", ctx, small), small, walk, init, 7)
    assert mine["sum_rate_bps"].mean() > fixed["sum_rate_bps"].mean()


def test_a_uav_at_the_optimum_of_a_static_crowd_stays(small):
    ctx = planning_context(small)
    ue = small.ue_trajectory(1, 3)[0]
    planner = make_planner("hill-climb", ctx, small)
    uav = initial_positions(small, use_disk_cache=False)
    for t in range(40):  # climb on one snapshot until no move gains
        moved = planner.plan(ue, uav, t)
        if np.array_equal(moved, uav):
            break
        uav = moved
    else:
        pytest.fail("no local optimum within 40 instants")
    assert (planner.chosen_actions() == STAY).all()


@pytest.mark.parametrize("vectorised", [True, False])
@pytest.mark.parametrize("n_uavs", [1, 2, 4, 12])
def test_move_scorer_rates_alone_are_each_uavs_rates_with_the_others_in_place(
    small, n_uavs, vectorised, monkeypatch
):
    """The vectorised path (small fleets) gives `rates(j, stay)` to the bit, the one by the
    fleet's two nearest UAVs (larger fleets) to 1e-12 with the same best move, coincident UAVs
    (a tie in the others' nearest) included."""
    monkeypatch.setattr(network, "ALONE_NUMPY_MAX_WORK", 10**9 if vectorised else 0)
    net = small.network()
    ue = small.ue_trajectory(1, 4)[0]
    rng = np.random.default_rng(n_uavs)
    uav = rng.uniform(0.0, [small.width_m, small.height_m], (n_uavs, 2))
    if n_uavs > 2:
        uav[2] = uav[1]
    scorer = MoveScorer(net, ue, uav, MOVES * 50.0, (small.width_m, small.height_m))
    got = scorer.rates_alone(STAY)
    want = np.stack([scorer.rates(j, np.full(n_uavs, STAY)) for j in range(n_uavs)])
    assert got.shape == (n_uavs, len(MOVES))
    if vectorised:
        assert got.tobytes() == want.tobytes()
    else:
        np.testing.assert_allclose(got, want, rtol=1e-12)
        np.testing.assert_array_equal(got.argmax(axis=1), want.argmax(axis=1))
    for j in range(n_uavs):  # and they are the sum rates of those layouts
        layouts = np.repeat(uav[None], len(MOVES), axis=0)
        layouts[:, j] = np.clip(uav[j] + MOVES * 50.0, 0.0, [small.width_m, small.height_m])
        np.testing.assert_allclose(got[j], sum_rate_batch(net, ue, layouts), rtol=1e-12)


def test_reach_fraction_moves_the_uavs_part_of_each_planned_hop(small):
    """`run_trace(..., reach_fraction=f)`: the planner's hop from where the UAVs are, covered
    f of the way, is where they are scored and where the next plan starts; f = 1 is the
    default trace exactly; f outside (0, 1] is refused."""
    ctx = planning_context(small)
    walk = small.ue_trajectory(None, 5)[:12]
    init = initial_positions(small, use_disk_cache=False)
    full = run_trace(make_planner("hill-climb", ctx, small), small, walk, init, 7)
    same = run_trace(make_planner("hill-climb", ctx, small), small, walk, init, 7, 1.0)
    assert same["sum_rate_bps"].tobytes() == full["sum_rate_bps"].tobytes()
    half = run_trace(make_planner("hill-climb", ctx, small), small, walk, init, 7, 0.5)
    planner = make_planner("hill-climb", ctx, small)
    planner.reset(init)
    uav = np.array(init, dtype=np.float64)
    for t in range(len(walk)):
        planned = planner.plan(walk[t], uav, t)
        uav = uav + 0.5 * (planned - uav)
        np.testing.assert_array_equal(half["uav_xy_m"][t], uav)
    assert not np.array_equal(half["uav_xy_m"], full["uav_xy_m"])
    with pytest.raises(ValueError, match=r"reach_fraction must be in \(0, 1\], got 0"):
        run_trace(make_planner("hill-climb", ctx, small), small, walk, init, 7, 0.0)


def test_evaluate_cli_refuses_a_reach_fraction_outside_0_1(capsys):
    from uavctl.train.evaluate import main

    with pytest.raises(SystemExit) as exc:
        main(["--reach-fraction", "1.5", "--planner", "fixed", "--no-reference"])
    assert exc.value.code == 2
    assert "--reach-fraction must be in (0, 1], got 1.5" in capsys.readouterr().err
