"""The reference planners: route oracle, lattice-refined exhaustive, planned-route baseline."""

from __future__ import annotations

import itertools
import tomllib
from pathlib import Path

import numpy as np
import pytest

from uavctl.evaluation import run_planner
from uavctl.netmodel.network import sum_rate, sum_rate_batch
from uavctl.planners import lattice as lattice_mod
from uavctl.planners import make_planner, planning_context
from uavctl.planners.exhaustive import ExhaustivePlanner
from uavctl.planners.hindsight import NoFutureWalkError
from uavctl.planners.lattice import (
    LATTICE_MOVES,
    LatticeRefinedPlanner,
    OneUAVScorer,
    StepLattice,
    lattice_for,
    refine_on_lattice,
)
from uavctl.planners.planned_route import PlannedRoutePlanner, parse_walks
from uavctl.planners.route_oracle import (
    RouteOracle,
    RouteOraclePlanner,
    max_step_m,
    route_objective,
)
from uavctl.ratios import window_bounds, window_ratios
from uavctl.scenario import parse_scenario
from uavctl.train.evaluate import compare, run_trace, table_markdown
from uavctl.train.reference import initial_positions

SMALL = Path(__file__).resolve().parent.parent / "scenarios" / "small.toml"


def small_scenario(**changes):
    tree = tomllib.loads(SMALL.read_text())
    for dotted, value in changes.items():
        *parents, key = dotted.split("__")
        node = tree
        for p in parents:
            node = node[p]
        node[key] = value
    return parse_scenario(tree, source="small-test")


@pytest.fixture(scope="module")
def small():
    return small_scenario(time__instants=40)


def test_one_uav_scorer_matches_the_exact_sum_rate(small, monkeypatch):
    ctx = planning_context(small)
    lat = lattice_for(ctx)
    scorer = OneUAVScorer(ctx.network, lat, small.width_m, small.height_m)
    ue = small.ue_trajectory(3, 5)[2]
    others = np.array([[300.0, 900.0]])
    cells = np.random.default_rng(0).choice(lat.n_cells, 60, replace=False)
    configs = np.concatenate(
        [np.repeat(others[None], len(cells), 0), lat.xy_of(cells)[:, None, :]], axis=1
    )
    exact = sum_rate_batch(ctx.network, ue, configs)
    fast = scorer.score_cells(ue, others)[cells]
    np.testing.assert_allclose(fast, exact, rtol=1e-6)
    monkeypatch.setattr(lattice_mod._kernels, "HAVE_NUMBA", False)
    np.testing.assert_allclose(scorer.score_cells(ue, others)[cells], exact, rtol=1e-6)


def test_lattice_through_a_point_and_off_lattice_points():
    lat = StepLattice.through(np.array([125.0, 375.0]), 50.0, 1500.0, 1500.0)
    assert (lat.x0_m, lat.y0_m, lat.nx, lat.ny) == (25.0, 25.0, 30, 30)
    assert np.allclose(lat.xy_of(lat.index_of(np.array([125.0, 375.0]))), [125.0, 375.0])
    with pytest.raises(ValueError, match="not on the lattice"):
        lat.index_of(np.array([130.0, 375.0]))


def test_route_dp_is_the_exact_optimum_for_one_uav():
    """With one UAV the coordinate DP is the global optimum: brute force over all 5^T routes."""
    sc = small_scenario(uavs__count=1, uavs__launch_xy_m=[[700.0, 700.0]], time__instants=4)
    ctx = planning_context(sc)
    walk = sc.ue_trajectory(4, 3)
    start = np.array([[375.0, 375.0]])
    oracle = RouteOracle(ctx.network, sc.width_m, sc.height_m, sc.uav_step_m, max_passes=1)
    solution = oracle.solve([walk], start)
    best = -np.inf
    step = LATTICE_MOVES * sc.uav_step_m
    for moves in itertools.product(range(5), repeat=4):
        route = start[0] + np.cumsum(step[list(moves)], axis=0)
        best = max(best, route_objective(ctx.network, [walk], route[:, None, :]))
    assert solution.objective_bps == pytest.approx(best, rel=1e-9)


def _check_route(route, initial, step_m):
    path = np.concatenate([initial[None], route], axis=0)
    d = np.abs(np.diff(path, axis=0))  # (T, M, 2)
    moved = d.sum(axis=-1)
    # every move is a stay or exactly one step along one axis
    assert np.all(np.isclose(moved, 0.0) | np.isclose(moved, step_m))
    assert np.all(np.isclose(d.min(axis=-1), 0.0))
    assert max_step_m(initial, route) <= step_m + 1e-9


def _check_causal_one_step(spec, scenario, cut=12):
    """The planner's positions up to instant `cut` are the same on two walks that agree up to
    there (causal), every move is one step or a stay; → (its trace on the first walk, that
    walk, the start)."""
    ctx = planning_context(scenario)
    init = initial_positions(scenario, use_disk_cache=False)
    walk = scenario.ue_trajectory(None, 7)
    other = walk.copy()
    other[cut:] = scenario.ue_trajectory(None, 8)[cut:]  # same past, another future
    a = run_trace(make_planner(spec, ctx, scenario), scenario, walk, init, 7)
    b = run_trace(make_planner(spec, ctx, scenario), scenario, other, init, 7)["uav_xy_m"]
    np.testing.assert_array_equal(a["uav_xy_m"][:cut], b[:cut])
    _check_route(a["uav_xy_m"], init, scenario.uav_step_m)
    _check_route(b, init, scenario.uav_step_m)
    return a, walk, init


def test_route_oracle_moves_one_step_at_most_and_never_scores_below_its_start(small):
    ctx = planning_context(small)
    init = initial_positions(small, use_disk_cache=False)
    walk = small.ue_trajectory(None, 7)
    oracle = RouteOracle(ctx.network, small.width_m, small.height_m, small.uav_step_m)
    # a deliberately good start: the route the oracle itself found with one pass; and a bad one
    rng = np.random.default_rng(1)
    wander = [init]
    for _ in range(len(walk) - 1):
        nxt = wander[-1] + LATTICE_MOVES[rng.integers(0, 5, len(init))] * small.uav_step_m
        wander.append(np.clip(nxt, 25.0, 1475.0))
    random_start = np.array(wander)
    one_pass = RouteOracle(
        ctx.network, small.width_m, small.height_m, small.uav_step_m, max_passes=1
    ).solve([walk], init)
    for starts in ({"random": random_start}, {"one-pass": one_pass.route_xy_m}):
        sol = oracle.solve([walk], init, starts=starts)
        _check_route(sol.route_xy_m, init, small.uav_step_m)
        for _name, route in starts.items():
            assert sol.objective_bps >= route_objective(ctx.network, [walk], route) * (1 - 1e-12)
        assert sol.objective_bps >= sol.start_objective_bps
        assert np.all(np.diff(sol.history_bps) >= 0.0)  # monotone, UAV update by UAV update
        assert sol.objective_bps == pytest.approx(
            route_objective(ctx.network, [walk], sol.route_xy_m), rel=1e-12
        )
    # the oracle beats the planners that only see the present
    greedy = route_objective(ctx.network, [walk], oracle.greedy_route(walk, init))
    assert sol.objective_bps > greedy


def test_route_oracle_gets_the_walk_from_the_evaluation_and_refuses_without(small, tmp_path):
    ctx = planning_context(small)
    init = initial_positions(small, use_disk_cache=False)
    walk = small.ue_trajectory(None, 4)
    planner = RouteOraclePlanner(ctx, cache_dir=tmp_path)
    planner.reset(init)
    with pytest.raises(NoFutureWalkError):
        planner.plan(walk[0], init, 0)
    trace = run_trace(planner, small, walk, init, 4)
    _check_route(trace["uav_xy_m"], init, small.uav_step_m)
    mean_channel = np.mean(
        [sum_rate(ctx.network, walk[t], trace["uav_xy_m"][t]) for t in range(40)]
    )
    assert mean_channel == pytest.approx(planner.solution.objective_bps, rel=1e-12)
    assert trace["extra"]["oracle_solve_s"] > 0
    assert list(tmp_path.glob("route_oracle_*.json"))  # cached by content
    # the uavctl eval path (run_planner) hands it the walk too, through the registry
    again = run_planner("route-oracle", small, ctx, walk, init, 4)
    assert again.label == "route-oracle"
    assert "oracle_objective_mean_channel_bps" in again.extra


def test_planned_route_is_causal(small, tmp_path):
    """It plans only on its training walks and flies the same route whatever walk it is on."""
    ctx = planning_context(small)
    init = initial_positions(small, use_disk_cache=False)
    evaluated = {7, 8}
    requested: list[int] = []

    def walk_source(instants, seed):
        if seed in evaluated:
            raise AssertionError(f"the planned route read the evaluated walk {seed}")
        requested.append(seed)
        return small.ue_trajectory(instants, seed)

    planner = PlannedRoutePlanner(ctx, small, (101, 102), walk_source, cache_dir=None)
    tracks = []
    for seed in sorted(evaluated):
        walk = small.ue_trajectory(None, seed)
        tracks.append(run_trace(planner, small, walk, init, seed)["uav_xy_m"])
    assert requested == [101, 102]  # planned once, on the training walks only
    np.testing.assert_array_equal(tracks[0], tracks[1])
    _check_route(tracks[0], init, small.uav_step_m)
    # it is the oracle's route for the training walks, not for the evaluated one
    oracle = RouteOracle(ctx.network, small.width_m, small.height_m, small.uav_step_m)
    train = oracle.solve([small.ue_trajectory(None, 101), small.ue_trajectory(None, 102)], init)
    np.testing.assert_allclose(tracks[0], train.route_xy_m)
    # a fresh planner given a different evaluated walk plans the very same route
    other = PlannedRoutePlanner(ctx, small, (101, 102), walk_source, cache_dir=None)
    walk9 = small.ue_trajectory(None, 9)
    np.testing.assert_array_equal(run_trace(other, small, walk9, init, 9)["uav_xy_m"], tracks[0])


def test_planned_route_specs_and_overlap_refused(small):
    assert parse_walks("101") == (101,)
    assert parse_walks("101-103,110") == (101, 102, 103, 110)
    with pytest.raises(ValueError, match="planned-route:abc"):
        parse_walks("abc")
    planner = make_planner("planned-route:101,102", planning_context(small), small)
    assert planner.training_walks == (101, 102)
    with pytest.raises(ValueError, match="also evaluated"):
        compare(small, ["planned-route:3"], [3], reference=False)


def test_lattice_refined_exhaustive_is_at_least_the_grid_optimum(small):
    ctx = planning_context(small)
    walk = small.ue_trajectory(None, 2)
    grid = ExhaustivePlanner(ctx)
    refined = LatticeRefinedPlanner(ctx)
    gains = []
    for t in (0, 20, 39):
        g = grid.plan(walk[t], np.zeros((2, 2)), t)
        r = refined.plan(walk[t], g, t)
        lat = refined.lattice
        for p in r:  # on the lattice
            lat.index_of(p)
        gains.append(sum_rate(ctx.network, walk[t], r) / sum_rate(ctx.network, walk[t], g))
    assert min(gains) >= 1.0
    assert max(gains) > 1.0  # off the grid there is something to gain
    # and the coordinate descent never scores below its start, from any start
    start = np.array([[25.0, 25.0], [1475.0, 1475.0]])
    _pos, value = refine_on_lattice(ctx.network, refined.scorer, walk[5], start)
    assert value >= sum_rate(ctx.network, walk[5], start)


def test_window_ratios():
    assert window_bounds(120, 50) == [(0, 50), (50, 100), (100, 120)]
    ref = np.ones(120)
    rates = np.concatenate([np.full(50, 0.5), np.ones(70)])
    w = window_ratios(rates, ref, 50)
    assert [x["ratio"] for x in w] == [0.5, 1.0, 1.0]
    with pytest.raises(ValueError):
        window_ratios(rates, ref[:10], 50)


def test_uavctl_eval_reports_full_and_per_window_ratios(small, tmp_path, monkeypatch):
    from uavctl.evaluation import run_evaluation, write_outputs

    monkeypatch.chdir(tmp_path)  # the oracle's cache (runs/cache) goes here
    result = run_evaluation(small, ["fixed", "exhaustive", "route-oracle"], 30, 3, progress=False)
    paths = write_outputs(result, tmp_path / "eval")
    summary = paths["summary"].read_text()
    import json

    planners = json.loads(summary)["planners"]
    oracle = planners["route-oracle"]
    assert len(oracle["window_ratios_to_exhaustive"]) == 1  # 30 instants: one window of 50
    assert oracle["min_window_ratio_to_exhaustive"] == pytest.approx(oracle["ratio_to_exhaustive"])
    assert oracle["ratio_to_exhaustive"] > planners["fixed"]["ratio_to_exhaustive"]
    assert "window_ratios_to_exhaustive" not in planners["exhaustive"]
    assert paths["window_ratio_png"].stat().st_size > 1000
    assert "worst 50-instant window" in paths["table"].read_text()


def test_ratios_on_an_exhaustive_stride_are_taken_on_those_instants(tmp_path):
    from uavctl.planners.reference_trace import exhaustive_trace

    sc = small_scenario(time__instants=20)
    full = compare(sc, ["fixed"], [1], None, True, True, 0, 10, tmp_path)
    sub = compare(sc, ["fixed"], [1], None, True, True, 0, 10, tmp_path, reference_stride=5)
    exh = exhaustive_trace(sc, 1, 1, 20, tmp_path)
    exh5 = exhaustive_trace(sc, 1, 1, 20, tmp_path, stride=5)  # taken from the full trace
    np.testing.assert_array_equal(exh5.sum_rate_bps, exh.sum_rate_bps[::5])
    assert list(exh5.instants) == [0, 5, 10, 15]
    init = initial_positions(sc, use_disk_cache=False)
    fixed = run_trace(make_planner("fixed", planning_context(sc), sc), sc,
                      sc.ue_trajectory(20, 1), init, 1)["sum_rate_bps"]  # fmt: skip
    f_full, f_sub = full["planners"]["fixed"], sub["planners"]["fixed"]
    assert f_full["ratio_to_exhaustive"] == pytest.approx(fixed.mean() / exh.sum_rate_bps.mean())
    assert f_sub["ratio_to_exhaustive"] == pytest.approx(
        fixed[::5].mean() / exh5.sum_rate_bps.mean()
    )
    assert f_sub["mean_sum_rate_bps"] == pytest.approx(fixed.mean())  # full horizon
    windows = f_sub["window_ratios_to_exhaustive"]
    assert [(w["start"], w["end"]) for w in windows] == [(0, 10), (10, 20)]
    assert windows[1]["ratio"] == pytest.approx(
        fixed[[10, 15]].mean() / exh.sum_rate_bps[[10, 15]].mean()
    )


def test_oracle_cache_keeps_each_pass_and_specs(small, tmp_path):
    from uavctl.planners.route_oracle import solve_cached

    ctx = planning_context(small)
    init = initial_positions(small, use_disk_cache=False)
    walk = small.ue_trajectory(20, 5)
    two = RouteOracle(ctx.network, small.width_m, small.height_m, small.uav_step_m, 2, rel_tol=0)
    one = RouteOracle(ctx.network, small.width_m, small.height_m, small.uav_step_m, 1, rel_tol=0)
    solve_cached(two, [walk], init, tmp_path)
    assert len(list(tmp_path.glob("route_oracle_*.json"))) == 2  # after pass 1, and the end
    cached_one = solve_cached(one, [walk], init, tmp_path)  # read, not solved
    np.testing.assert_array_equal(cached_one.route_xy_m, one.solve([walk], init).route_xy_m)
    # a 3-pass solve continues the cached 2-pass one: the same as solving from the start
    three = RouteOracle(ctx.network, small.width_m, small.height_m, small.uav_step_m, 3, rel_tol=0)
    resumed = solve_cached(three, [walk], init, tmp_path)
    fresh = three.solve([walk], init)
    np.testing.assert_array_equal(resumed.route_xy_m, fresh.route_xy_m)
    assert resumed.history_bps == pytest.approx(fresh.history_bps, rel=1e-12)
    assert make_planner("route-oracle:3", ctx, small).oracle.max_passes == 3
    with pytest.raises(ValueError, match="passes"):
        make_planner("route-oracle:x", ctx, small)


def test_anchored_starts_reach_the_target_by_the_anchor_and_only_raise_the_objective(
    small, tmp_path
):
    from uavctl.planners.route_oracle import GridOptimumTarget, oracle_for, solve_cached

    ctx = planning_context(small)
    init = initial_positions(small, use_disk_cache=False)
    walk = small.ue_trajectory(None, 6)
    oracle = oracle_for(ctx, max_passes=2, anchor_every=15)
    oracle.anchor_window = 10  # the paper's 50 is T here
    assert oracle.anchors(40) == [15, 30]
    target = GridOptimumTarget(ctx)(walk[15])
    route = oracle.anchored_route([walk], init, 15)
    _check_route(route, init, small.uav_step_m)
    # at the anchor's eve every UAV is on the target's lattice cell nearest to one target slot
    before = route[14]
    for xy in before:
        assert np.min(np.abs(target - xy).sum(axis=1)) <= small.uav_step_m + 1e-9
    assert np.all(route[25:] == route[24])  # after the anchor's window the UAVs hold
    plain = oracle_for(ctx, max_passes=2, anchor_every=0)
    assert plain.anchors(40) == []
    default = solve_cached(plain, [walk], init, None)
    best = solve_cached(oracle, [walk], init, tmp_path)
    _check_route(best.route_xy_m, init, small.uav_step_m)
    assert best.objective_bps >= default.objective_bps
    for anchor in (15, 30):
        one = oracle.solve([walk], init, anchor=anchor)
        assert one.start_name == f"anchor@{anchor}"
        assert one.objective_bps >= route_objective(
            ctx.network, [walk], oracle.anchored_route([walk], init, anchor)
        ) * (1 - 1e-12)
        assert best.objective_bps >= one.objective_bps
    assert best.objective_bps == pytest.approx(
        route_objective(ctx.network, [walk], best.route_xy_m), rel=1e-12
    )
    # every start is cached on its own: a second solve reads all three
    cached = solve_cached(oracle, [walk], init, tmp_path)
    np.testing.assert_array_equal(cached.route_xy_m, best.route_xy_m)
    with pytest.raises(ValueError, match="anchor instant"):
        oracle.anchored_route([walk], init, 40)
    with pytest.raises(ValueError, match="anchor_target"):
        RouteOracle(ctx.network, small.width_m, small.height_m, small.uav_step_m, anchor_every=5)
    assert make_planner("route-oracle:1,20", ctx, small).oracle.anchor_every == 20
    assert make_planner("route-oracle:1,0", ctx, small).oracle.anchor_every == 0
    assert make_planner("planned-route:101:2,0", ctx, small).oracle.anchor_every == 0
    with pytest.raises(ValueError, match="anchor period"):
        make_planner("route-oracle:2,x", ctx, small)
    from uavctl.planners import planner_label

    # the settings stay in the column name (a "/" there would be read as a path and cut)
    assert planner_label("route-oracle:2,0") == "route-oracle:2,0"
    assert planner_label("planned-route:101:2,0") == "planned-route:101:2,0"


def test_table_without_a_reference_shows_sum_rates_not_ratios(small):
    """With reference=False there is nothing to divide by: the table gives each walk's mean
    sum rate and the ratio to k-means, never a column of 1.000 'to the None reference'."""
    result = compare(small, ["fixed", "kmeans"], [2, 3], instants=6, reference=False)
    table = table_markdown(result)
    assert "None" not in table
    fixed = result["planners"]["fixed"]
    row = next(line for line in table.splitlines() if line.startswith("| fixed |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    want = [f"{r / 1e6:.1f}" for r in fixed["mean_sum_rate_bps_per_seed"]]
    assert cells[1:3] == want
    assert cells[4] == f"{fixed['ratio_to_kmeans']:.3f}"
