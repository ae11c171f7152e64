"""Training environment: API checkers, agreement with the network model, reward semantics."""

from __future__ import annotations

import numpy as np
import pytest

from uavctl.netmodel.network import sum_rate
from uavctl.netmodel.reward import REWARD_SAME, paper_reward
from uavctl.policy import ObservationSpec
from uavctl.scenario import load_scenario
from uavctl.train.env import BatchedMovementEnv, UAVParallelEnv, make_round_robin_env
from uavctl.train.reference import initial_positions

SMALL = "scenarios/small.toml"


@pytest.fixture(scope="module")
def small():
    sc = load_scenario(SMALL)
    return sc, initial_positions(sc)


def test_parallel_api(small) -> None:
    pytest.importorskip("pettingzoo")
    from pettingzoo.test import parallel_api_test

    sc, init = small
    for encoding, params in (("xy", {}), ("grid", {"grid_cells": 4})):
        env = UAVParallelEnv(sc, init, encoding=encoding, instants=12, **params)
        parallel_api_test(env, num_cycles=40)


def test_round_robin_gymnasium_api(small) -> None:
    pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    sc, init = small
    env = make_round_robin_env(sc, init, encoding="grid", grid_cells=4, instants=10)
    check_env(env, skip_render_check=True)
    env.reset(seed=3)
    steps, done = 0, False
    while not done:
        _, _, term, trunc, info = env.step(env.action_space.sample())
        steps += 1
        done = term or trunc
    assert steps == 10 * sc.n_uavs and "sum_rate_bps" in info


def test_batched_env_matches_network_model(small) -> None:
    sc, init = small
    spec = ObservationSpec.for_scenario("grid", 1, sc, grid_cells=4)
    env = BatchedMovementEnv(sc, 3, spec, init, instants=8)
    env.reset([11, 12, 13])
    rng = np.random.default_rng(0)
    net = sc.network()
    for t in range(8):
        ue = env.ue_traj_m[:, t].copy()
        before = env.uav_xy_m.copy()
        actions = rng.integers(0, 5, (3, sc.n_uavs))
        _, rewards, rates, done = env.step(actions)
        for e in range(3):
            # the reported sum rate is the network model's, on the instant's snapshot
            assert rates[e] == pytest.approx(sum_rate(net, ue[e], env.uav_xy_m[e]), rel=1e-12)
            # agent j's reward is the change its own move caused, after agents < j moved
            pos = before[e].copy()
            prev = sum_rate(net, ue[e], pos)
            for j in range(sc.n_uavs):
                pos[j] = env.uav_xy_m[e, j]
                cur = sum_rate(net, ue[e], pos)
                assert rewards[e, j] == paper_reward(prev, cur)
                prev = cur
        assert np.all(env.uav_xy_m >= 0) and np.all(env.uav_xy_m <= sc.width_m)
        assert done == (t == 7)


def test_stay_scores_same_and_walks_reproduce(small) -> None:
    sc, init = small
    spec = ObservationSpec.for_scenario("xy", 1, sc)
    env = BatchedMovementEnv(sc, 2, spec, init, instants=5)
    env.reset([5, 5])
    _, rewards, _, _ = env.step(np.full((2, sc.n_uavs), 4))
    assert np.all(rewards == REWARD_SAME)
    assert np.array_equal(env.ue_traj_m[0], env.ue_traj_m[1])
    # walk seed w is exactly Scenario.ue_trajectory(walk_seed=w)
    np.testing.assert_array_equal(env.ue_traj_m[0], sc.ue_trajectory(5, 5))


def test_rate_change_reward_is_the_size_of_the_own_move_change(small) -> None:
    from uavctl.netmodel.reward import rate_change_reward

    np.testing.assert_allclose(
        rate_change_reward([100.0, 100.0, 100.0], [101.0, 99.5, 300.0]), [1.0, -0.5, 10.0]
    )  # fmt: skip  (1 % → 1.0, clipped at ±10)
    sc, init = small
    spec = ObservationSpec.for_scenario("xy", 1, sc)
    env = BatchedMovementEnv(sc, 2, spec, init, instants=3, reward="rate-change")
    env.reset([5, 6])
    before = env._sum_rate()
    r0 = env.move_agent(0, np.array([0, 4]))  # UAV 0 moves +x in episode 0, stays in 1
    after = env._sum_rate()
    np.testing.assert_allclose(r0, np.clip(100 * (after - before) / before, -10, 10))
    assert r0[1] == 0.0  # staying changes nothing: no ±0.2 sign reward
    with pytest.raises(ValueError, match="unknown reward"):
        BatchedMovementEnv(sc, 1, spec, init, instants=3, reward="sign")


def test_vehicles_that_stop_short_cover_their_share_of_each_hop() -> None:
    """`reach_fraction` f per env: a UAV ends f of its hop along it (clipped hops too), and its
    reward is scored there; f = 1 is the plain move."""
    from uavctl.netmodel.mobility import MOVES
    from uavctl.policy.observation import ObservationSpec
    from uavctl.scenario import load_scenario
    from uavctl.train.env import BatchedMovementEnv

    sc = load_scenario("scenarios/small.toml")
    spec = ObservationSpec.for_scenario("xy", 1, sc)
    start = np.tile([[sc.width_m / 2, sc.height_m / 2]], (sc.n_uavs, 1))
    start[0] = [10.0, sc.height_m / 2]  # a hop west is clipped at the edge
    envs = [BatchedMovementEnv(sc, 2, spec, start, 5) for _ in range(2)]
    for env in envs:
        env.reset([1, 2])
    envs[1].reach_fraction = np.array([0.5, 1.0])
    west = int(np.flatnonzero((MOVES == [-1, 0]).all(axis=1))[0])
    actions = np.full((2, sc.n_uavs), west)
    _, r_full, _, _ = envs[0].step(actions)
    _, r_part, _, _ = envs[1].step(actions)
    full_hop = envs[0].uav_xy_m - start
    np.testing.assert_allclose(envs[1].uav_xy_m[0], start + 0.5 * full_hop[0])
    np.testing.assert_array_equal(envs[1].uav_xy_m[1], envs[0].uav_xy_m[1])
    np.testing.assert_array_equal(r_part[1], r_full[1])
    assert full_hop[0, 0, 0] == -10.0  # the clipped hop, then half of it
