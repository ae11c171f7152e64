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
