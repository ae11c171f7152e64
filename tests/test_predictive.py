"""`predictive[:H]`: the causal receding-horizon reference, and DAgger's labelling from it."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from uavctl.netmodel.network import sum_rate
from uavctl.planners import make_planner, planning_context
from uavctl.planners.lattice import LATTICE_MOVES
from uavctl.planners.predictive import PredictivePlanner, forecast_ues
from uavctl.train.evaluate import run_trace
from uavctl.train.reference import initial_positions

from .test_references import _check_causal_one_step, small_scenario


@pytest.fixture(scope="module")
def small():
    return small_scenario(time__instants=30)


def test_forecast_is_constant_velocity_damped_and_inside_the_area():
    past = [np.array([[100.0, 100.0], [900.0, 500.0]]) + k * np.array([[10.0, 0.0], [0.0, 50.0]])
            for k in range(4)]  # fmt: skip
    f = forecast_ues(past, 10, 1000.0, 1000.0)
    np.testing.assert_allclose(f[0], past[-1])  # h = 0 is the snapshot itself
    np.testing.assert_allclose(f[3, 0], past[-1][0] + [30.0, 0.0])
    assert f[:, 1, 1].max() == 1000.0  # clipped at the edge, not beyond
    damped = forecast_ues(past, 200, 1e6, 1e6, damping_instants=5.0)
    travel = damped[-1, 0, 0] - past[-1][0, 0]
    assert 0.0 < travel <= 10.0 * 5.0 + 1e-9  # at most v·τ further
    np.testing.assert_allclose(forecast_ues(past[-1:], 3, 1e6, 1e6)[2], past[-1])  # no history


def test_one_uav_static_crowd_plan_is_the_brute_force_optimum():
    """One UAV, UEs that do not move: the window DP's first move starts the best H-step route
    (all 5^H routes enumerated), with the planner's own discount."""
    sc = small_scenario(uavs__count=1, uavs__launch_xy_m=[[700.0, 700.0]], time__instants=6)
    ctx = planning_context(sc)
    ue = sc.ue_trajectory(1, 3)[0]
    start = np.array([[375.0, 375.0]])
    h = 4
    planner = PredictivePlanner(ctx, horizon=h, history=1, discount=0.9, long_horizon=0)
    planner.reset(start)
    planner.plan(ue, start, 0)
    step = LATTICE_MOVES * sc.uav_step_m
    best, best_first = -np.inf, None
    for moves in itertools.product(range(5), repeat=h):
        route = start[0] + np.cumsum(step[list(moves)], axis=0)
        if np.any(route < 0.0) or np.any(route > sc.width_m):
            continue
        value = sum(0.9**k * sum_rate(ctx.network, ue, route[k][None]) for k in range(h))
        if best_first is None or value > best * (1.0 + 1e-9):
            best, best_first = value, route[0]
    planned = sum(0.9**k * sum_rate(ctx.network, ue, planner._plan[k]) for k in range(h))
    assert planned == pytest.approx(best, rel=1e-6)


def test_predictive_moves_one_step_and_is_causal(small):
    """Its positions up to instant t are the same on two walks that agree up to t."""
    _check_causal_one_step("predictive:5", small)


def test_predictive_beats_staying_put(small):
    ctx = planning_context(small)
    init = initial_positions(small, use_disk_cache=False)
    walk = small.ue_trajectory(None, 7)
    mine = run_trace(make_planner("predictive:6", ctx, small), small, walk, init, 7)
    fixed = run_trace(make_planner("fixed", ctx, small), small, walk, init, 7)
    assert mine["sum_rate_bps"].mean() > fixed["sum_rate_bps"].mean()


@pytest.mark.parametrize("spec", ["predictive:0", "predictive:x", "predictive:-3"])
def test_bad_horizon_refused(small, spec):
    with pytest.raises(ValueError, match=r"H must be an integer in 1 … \d+"):
        make_planner(spec, planning_context(small), small)


def test_move_labels_name_the_teachers_moves():
    from uavctl.policy import load_bundle
    from uavctl.train.dagger import move_labels

    bundle = load_bundle("policies/dqn-crowd")
    here = np.array([[500.0, 500.0], [1000.0, 1000.0], [0.0, 0.0], [250.0, 250.0]])
    actions = np.array([0, 2, 4, 1])
    there = here + bundle.moves[actions] * bundle.step_m
    np.testing.assert_array_equal(move_labels(bundle, here, there), actions)


def test_dagger_refuses_evaluation_walks_and_an_oracle_teacher(tmp_path):
    from uavctl.train.dagger import DaggerArgs, train

    with pytest.raises(ValueError, match="evaluation walks"):
        train(DaggerArgs(walks=(1, 201), out=str(tmp_path / "a")))
    with pytest.raises(ValueError, match="overlap"):
        train(DaggerArgs(variants=(64,), validation_variants=(64,), out=str(tmp_path / "b")))
    with pytest.raises(ValueError, match="causal"):
        train(
            DaggerArgs(
                walks=(201,), variants=(), validation_walks=(202,), validation_variants=(),
                teacher="route-oracle", instants=3, iterations=0, out=str(tmp_path / "c"),
            )
        )  # fmt: skip


def test_dagger_end_to_end_writes_a_loadable_student(tmp_path):
    """A tiny run: the teacher's labels are learnt (accuracy reported), every round's student
    and the best one are bundles that load and fly, and the record names the method."""
    import json

    from uavctl.policy import load_bundle
    from uavctl.train.dagger import DaggerArgs, train

    out = tmp_path / "dag"
    path = train(
        DaggerArgs(
            walks=(201,), variants=(0,), validation_walks=(202,), validation_variants=(),
            teacher="predictive:3", iterations=1, gradient_steps=30, instants=6, out=str(out),
        )
    )  # fmt: skip
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == ["parent", 0, 1]
    assert rows[1]["flown_by"] == "teacher" and rows[2]["flown_by"] == "student"
    assert rows[2]["samples"] == 2 * rows[1]["samples"] == 2 * 2 * 6  # aggregated
    assert 0.0 <= rows[2]["train_accuracy"] <= 1.0
    best = max(r["val_sum_rate_bps"] for r in rows)
    for name in ("round0", "round1", "bundle"):
        bundle = load_bundle(out / name)
        assert bundle.metadata["training"]["method"] == "dagger"
        assert bundle.metadata["results"] == {}
    kept = load_bundle(path)
    assert kept.metadata["training_progress"]["val_sum_rate_bps_mean_channel"] == best
    with pytest.raises(FileExistsError, match="exists"):
        train(DaggerArgs(out=str(out)))


def test_predictive_plans_from_reported_positions_off_the_lattice(small):
    """In flight the reported positions are noisy (off the lattice, even outside the area)."""
    ctx = planning_context(small)
    planner = make_planner("predictive:4", ctx, small)
    walk = small.ue_trajectory(None, 7)
    rng = np.random.default_rng(0)
    uav = initial_positions(small, use_disk_cache=False)
    planner.reset(uav)
    for t in range(6):
        reported = uav + rng.normal(0.0, 3.0, uav.shape)
        reported[0] = [-1.5, small.height_m + 2.0]  # just outside the corner
        nxt = planner.plan(walk[t], reported, t)
        inside = ctx.clamp_to_area(reported)
        assert np.all(np.abs(nxt - inside).sum(axis=1) <= small.uav_step_m + 1e-6)
        uav = nxt
