"""Route-oracle demonstrations (DQfD): walks, actions, transitions and the margin loss."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from uavctl.netmodel.mobility import MOVES
from uavctl.scenario import load_scenario
from uavctl.train.demos import (
    demo_transitions,
    demo_walks,
    load_demonstrations,
    oracle_route,
    route_actions,
)
from uavctl.train.dqn import make_args, observation_spec_from_args, read_scalars, train
from uavctl.train.env import BatchedMovementEnv, training_walk_seed
from uavctl.train.reference import initial_positions
from uavctl.train.td import TDLearner
from uavctl.variants import split

SMALL = "scenarios/small.toml"


def test_demo_walks_stay_off_evaluation_training_and_held_out_walks() -> None:
    walks = demo_walks("paper", 1, 5, 4)
    seeds = [w.walk_seed for w in walks]
    assert len(set(seeds)) == len(seeds)
    assert min(seeds) >= 1_000_000  # evaluation walks are < 10⁶
    assert not set(seeds) & {training_walk_seed(1, e) for e in range(5000)}
    variants = [int(w.scenario.split(":")[1]) for w in walks if w.scenario.startswith("variant:")]
    assert variants == split("train", 4)
    assert not set(variants) & set(split("held-out"))


def test_route_actions_fly_the_route_and_refuse_an_off_lattice_one() -> None:
    rng = np.random.default_rng(0)
    initial = np.array([[1000.0, 1000.0], [2000.0, 3000.0]])
    actions = rng.integers(0, 5, (30, 2))
    route = initial + np.cumsum(MOVES[actions] * 50.0, axis=0)
    np.testing.assert_array_equal(route_actions(initial, route, 50.0), actions)
    route[7, 1, 0] += 20.0
    with pytest.raises(ValueError, match="lattice"):
        route_actions(initial, route, 50.0)


def test_demonstrations_replay_the_oracle_route_and_its_rewards(tmp_path: Path) -> None:
    scenario = load_scenario(SMALL)
    args = make_args("dqn-grid", scenario=SMALL, encoding="ego", encoding_version=1,
                     reward="rate-change", demo_walks=2, instants=12)  # fmt: skip
    spec = observation_spec_from_args(args, scenario)
    initial = initial_positions(scenario)
    obs, act, ret, _ = load_demonstrations(args, scenario, spec, initial, 12, cache_dir=tmp_path,
                                             progress=False)  # fmt: skip
    m = scenario.n_uavs
    assert obs.shape == (m, 2 * 12, spec.obs_dim) and act.shape == ret.shape == (m, 24)
    # the same actions flown again in a fresh env give the oracle's route, positions and rewards
    walk = demo_walks(SMALL, args.seed, 2, 0)[0]
    route = oracle_route(walk, initial, 12, 1, tmp_path)
    actions = route_actions(initial, route, scenario.uav_step_m)
    env = BatchedMovementEnv(scenario, 1, spec, initial, 12, reward="rate-change")
    traj = scenario.ue_trajectory(12, walk.walk_seed)[None]
    _, a2, r2, _ = demo_transitions(env, traj, actions[None])
    # transitions are ordered instant-major (t, walk): walk 0 is every other one
    np.testing.assert_array_equal(act[:, 0::2], a2)
    np.testing.assert_allclose(ret[:, 0::2], r2, rtol=1e-6)
    np.testing.assert_allclose(env.uav_xy_m[0], route[-1])
    # the oracle beats standing still on that walk, so its moves are not all "stay"
    assert (act != 4).any()


def test_demo_variants_may_not_reach_the_validation_variants() -> None:
    args = make_args("dqn-grid", train_variants=2, validation_variants=1, demo_variants=3)
    scenario = load_scenario("paper")
    with pytest.raises(ValueError, match="validation variants"):
        load_demonstrations(args, scenario, None, initial_positions(scenario), 5, progress=False)


def test_margin_loss_makes_the_demonstrated_action_greedy() -> None:
    args = make_args(
        "paper", batch_size=32, learning_rate=0.01, seed=2, demo_margin=0.8, hidden_sizes=(32, 32)
    )
    torch.manual_seed(0)
    td = TDLearner(args, 2, 3)
    g = torch.Generator().manual_seed(4)
    obs = torch.rand((2, 64, 3), generator=g)
    expert = (obs[..., 0] * 5).long().clamp(max=4)  # a state-dependent demonstrated action
    td.set_demonstrations(obs, expert, torch.zeros((2, 64)), obs)
    before = (td.greedy(obs) == expert).float().mean().item()
    for _ in range(800):
        td.update(demo_only=True)
    after = (td.greedy(obs) == expert).float().mean().item()
    assert after > 0.9 > before, (before, after)
    # Q of the demonstrated action leads the others by about the margin
    q = td.q_net(obs).detach()
    others = q.scatter(-1, expert[..., None], -1e9).max(-1)[0]
    lead = q.gather(-1, expert[..., None])[..., 0] - others
    assert float(lead.median()) > 0.3


def test_training_with_demonstrations_pretrains_and_mixes_them(tmp_path: Path) -> None:
    args = make_args(
        "dqn-grid", scenario=SMALL, encoding="ego", encoding_version=1, reward="rate-change",
        seed=3, episodes=8, n_envs=8, instants=12, demo_walks=2, demo_pretrain_steps=60,
        batch_size=32, learning_starts=32, validation_seeds=(101,), eval_every_episodes=8,
        progress=False, out_dir=str(tmp_path), run_name="demo",
    )  # fmt: skip
    result = train(args)
    scalars = read_scalars(result.run_dir / "scalars.csv")
    assert scalars["pretrain/steps"][-1][1] == 60
    assert 0.0 <= scalars["pretrain/demo_agreement"][-1][1] <= 1.0
    assert "charts/demo_agreement" in scalars  # demo samples in the episodes' mini-batches


def test_oracle_potential_is_zero_on_the_oracle_route_and_bounds_its_value(tmp_path: Path) -> None:
    from uavctl.planners import planning_context
    from uavctl.planners.route_oracle import RouteOracle, route_objective
    from uavctl.train.demos import oracle_potential, walk_trajectory

    scenario = load_scenario(SMALL)
    initial = initial_positions(scenario)
    walk = demo_walks(SMALL, 1, 1, 0)[0]
    phis, origin = oracle_potential(walk, initial, 15, 1, tmp_path)
    route = oracle_route(walk, initial, 15, 1, tmp_path)
    before = np.concatenate([initial[None], route[:-1]], axis=0)
    for j, phi in enumerate(phis):
        assert phi.shape[0] == 16 and np.isfinite(phi).all()
        cells = np.rint((before[:, j] - origin[j]) / scenario.uav_step_m).astype(np.int64)
        np.testing.assert_allclose(phi[np.arange(15), cells[:, 1], cells[:, 0]], 0.0, atol=1e-6)
        assert not phi[-1].any()  # nothing to go after the last instant
        assert phi.min() < -0.01  # cells away from the route are worth less
    # the value to go from the start bounds the route's own total (the DP is exact per UAV)
    ctx = planning_context(scenario)
    oracle = RouteOracle(ctx.network, ctx.area_width_m, ctx.area_height_m, ctx.step_m, 1)
    traj = walk_trajectory(walk, 15)
    total = 15 * route_objective(ctx.network, [traj], route)
    for j in range(len(initial)):
        lat, to_go = oracle.value_to_go([traj], route, initial, j)
        k, i = divmod(lat.index_of(initial[j]), lat.nx)
        assert to_go[0, k, i] >= total * (1 - 1e-7)  # scorer vs exact: ~1e-9
    again, _ = oracle_potential(walk, initial, 15, 1, tmp_path)  # from the cache
    assert all(np.array_equal(a, b) for a, b in zip(phis, again, strict=True))


def test_shaping_adds_the_change_of_potential_to_the_moving_agent_only() -> None:
    from uavctl.train.env import Potential

    scenario = load_scenario(SMALL)
    args = make_args("dqn-grid", scenario=SMALL, encoding="ego", encoding_version=1)
    spec = observation_spec_from_args(args, scenario)
    initial = initial_positions(scenario)
    m = scenario.n_uavs
    rng = np.random.default_rng(3)
    values = [rng.normal(size=(2, 7, 40, 40)).astype(np.float32) for _ in range(m)]
    origin = initial - 50.0 * 5  # the start is cell (5, 5) of every lattice
    potential = Potential(values, origin, 50.0, gamma=1.0)
    traj = np.stack([scenario.ue_trajectory(6, s) for s in (5, 6, 7)])
    actions = rng.integers(0, 5, (3, 6, m))
    plain = BatchedMovementEnv(scenario, 3, spec, initial, 6, reward="rate-change")
    shaped = BatchedMovementEnv(scenario, 3, spec, initial, 6, reward="rate-change")
    plain.set_trajectories(traj)
    shaped.set_trajectories(traj)
    rows = np.array([1, -1, 0])
    shaped.set_potential(potential, rows)
    for t in range(6):
        before = shaped.uav_xy_m.copy()
        _, r0, _, _ = plain.step(actions[:, t])
        _, r1, _, _ = shaped.step(actions[:, t])
        after = shaped.uav_xy_m
        for e, row in enumerate(rows):
            for j in range(m):
                if row < 0:
                    assert r1[e, j] == r0[e, j]
                    continue
                cb = np.rint((before[e, j] - origin[j]) / 50.0).astype(int)
                ca = np.rint((after[e, j] - origin[j]) / 50.0).astype(int)
                f = values[j][row, t + 1, ca[1], ca[0]] - values[j][row, t, cb[1], cb[0]]
                assert r1[e, j] == pytest.approx(r0[e, j] + f, rel=1e-6, abs=1e-6)


def test_training_with_shaping_flies_the_demonstration_walks(tmp_path: Path) -> None:
    args = make_args(
        "dqn-grid", scenario=SMALL, encoding="ego", encoding_version=1, reward="rate-change",
        seed=4, episodes=8, n_envs=4, instants=10, demo_walks=2, demo_batch_share=0.0,
        shaping_scale=10.0, shaping_share=1.0, batch_size=16, learning_starts=16,
        eval_every_episodes=0, progress=False, out_dir=str(tmp_path), run_name="shaped",
    )  # fmt: skip
    result = train(args)
    assert result.episodes == 8
    scalars = read_scalars(result.run_dir / "scalars.csv")
    assert "pretrain/steps" not in scalars  # no demonstration transitions were asked for


def test_a_causal_teacher_demonstrates_its_own_flown_route(tmp_path: Path) -> None:
    """`demo_teacher = predictive`: the demonstrations are the moves the causal planner flies
    on the demonstration walks (cached), and an oracle passed as a "teacher" is refused."""
    from uavctl.planners import make_planner, planning_context
    from uavctl.train.demos import teacher_route
    from uavctl.train.evaluate import run_trace

    scenario = load_scenario(SMALL)
    initial = initial_positions(scenario)
    walk = demo_walks(SMALL, 1, 1, 0)[0]
    route = teacher_route(walk, initial, 8, "predictive:3", tmp_path)
    assert list(tmp_path.glob("teacher_*.npy"))  # cached
    np.testing.assert_array_equal(teacher_route(walk, initial, 8, "predictive:3", tmp_path), route)
    flown = run_trace(
        make_planner("predictive:3", planning_context(scenario), scenario), scenario,
        scenario.ue_trajectory(8, walk.walk_seed), initial, walk.walk_seed,
    )["uav_xy_m"]  # fmt: skip
    np.testing.assert_array_equal(route, flown)
    route_actions(initial, route, scenario.uav_step_m)  # on the step lattice
    args = make_args("dqn-grid", scenario=SMALL, encoding="ego", encoding_version=1,
                     reward="rate-change", demo_walks=1, instants=8,
                     demo_teacher="predictive:3")  # fmt: skip
    spec = observation_spec_from_args(args, scenario)
    _, act, _, _ = load_demonstrations(args, scenario, spec, initial, 8, cache_dir=tmp_path,
                                       progress=False)  # fmt: skip
    np.testing.assert_array_equal(act[:, :8].T, route_actions(initial, route, scenario.uav_step_m))
    with pytest.raises(ValueError, match="future walk"):
        teacher_route(walk, initial, 8, "route-oracle", None)
