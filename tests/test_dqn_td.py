"""The one TD learner (`uavctl.train.td`) and the settings online / from-runs learning derive."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch

from uavctl.policy import NetworkSpec, ObservationSpec, load_bundle, save_bundle
from uavctl.train.dqn import make_args
from uavctl.train.online import (
    FlownTransitionLearner,
    LearnSettings,
    parse_overrides,
)
from uavctl.train.td import NStepWindow, ReplayMemory, TDLearner

GAMMA = 0.9


def _bundle(tmp_path: Path, **training: object) -> Path:
    """A random `xy` bundle for 2 UAVs whose training record is the paper's with `training`."""
    spec = ObservationSpec("xy", 1, 2, 1000.0, 1000.0, 20)
    net = NetworkSpec(2, spec.obs_dim, (10,))
    rng = np.random.default_rng(3)
    weights = [
        (
            rng.uniform(-0.5, 0.5, (2, n_in, n_out)).astype(np.float32),
            rng.uniform(-0.5, 0.5, (2, n_out)).astype(np.float32),
        )
        for n_in, n_out in net.layer_shapes()
    ]
    meta = {
        "preset": "paper",
        "step_m": 50.0,
        "scenario": {"name": "t", "content_hash": "0" * 64},
        "training": asdict(make_args("paper", **training)),
    }
    return save_bundle(tmp_path / "b", net, spec, weights, meta)


def test_n_step_window_returns_and_restarts_at_a_gap() -> None:
    w = NStepWindow(3, GAMMA)
    out = [w.push(f"s{t}", t, float(t + 1), f"s{t + 1}", key=t) for t in range(5)]
    assert out[:2] == [None, None]
    s, a, ret, s_n = out[2]
    assert (s, a, s_n) == ("s0", 0, "s3")
    assert ret == pytest.approx(1 + 2 * GAMMA + 3 * GAMMA**2)
    assert out[4][0] == "s2" and out[4][3] == "s5"
    # instant 7 does not follow 4: the window restarts, nothing spans the gap
    assert w.push("s7", 7, 1.0, "s8", key=7) is None
    assert w.push("s8", 8, 1.0, "s9", key=8) is None
    assert w.push("s9", 9, 1.0, "s10", key=9)[0] == "s7"
    assert NStepWindow(1, GAMMA).push("s", 1, 2.0, "s'") == ("s", 1, 2.0, "s'")


def test_n_step_bundle_fine_tunes_with_n_step_returns(tmp_path: Path) -> None:
    """Issue 11 §2: a 3-step bundle's flown transitions are stored as 3-step returns and the
    TD target discounts by γ³ (before, LearnSettings dropped n_step: 1-step silently)."""
    bundle = load_bundle(_bundle(tmp_path, n_step=3, gamma=GAMMA))
    settings = LearnSettings.from_bundle(bundle, batch_size=4, learning_starts=2)
    assert settings.args.n_step == 3 and settings.args.gamma == GAMMA
    assert settings.to_json()["n_step"] == 3
    learner = FlownTransitionLearner(bundle, settings)
    obs = [np.full(2, t, np.float32) for t in range(7)]
    for t in range(6):  # agent 0 flies 6 instants in a row, agent 1 only instants 0, 1, 4, 5
        learner.add(t, 0, obs[t], t % 5, float(t + 1), obs[t + 1])
        if t in (0, 1, 4, 5):
            learner.add(t, 1, obs[t], 0, 1.0, obs[t + 1])
    mem = learner.td.memory
    assert mem.size.tolist() == [4, 0]  # agent 1 never flew three consecutive instants
    returns = [(t + 1) + (t + 2) * GAMMA + (t + 3) * GAMMA**2 for t in range(4)]
    np.testing.assert_allclose(mem.rewards[0, :4].numpy(), returns, rtol=1e-6)
    np.testing.assert_array_equal(mem.next_obs[0, :4, 0].numpy(), [3, 4, 5, 6])
    np.testing.assert_array_equal(mem.actions[0, :4].numpy(), [0, 1, 2, 3])

    # the TD target bootstraps with γ^n: with Q ≡ c everywhere the loss is (c − r − γ³c)²
    c = 2.0
    with torch.no_grad():
        for net in (learner.td.q_net, learner.td.target_net):
            for name, p in net.named_parameters():
                p.zero_()
                if name == f"b{net.n_layers - 1}":
                    p.fill_(c)
    replay_gen = torch.Generator()
    replay_gen.set_state(learner.td.generator.get_state())
    _, _, r, _ = mem.sample(4, replay_gen)  # the mini-batch the update will draw
    assert learner.update()
    expected = ((c - r[0] - GAMMA**3 * c) ** 2).mean().item()  # agent 1 is not ready: masked
    one_step = ((c - r[0] - GAMMA * c) ** 2).mean().item()
    assert learner.last_loss == pytest.approx(expected, rel=1e-5)
    assert abs(one_step - expected) > 1.0


def test_learn_settings_come_from_args(tmp_path: Path) -> None:
    bundle = load_bundle(_bundle(tmp_path, double_dqn=True, loss="huber", learning_starts=200))
    s = LearnSettings.from_bundle(bundle)
    assert s.args.double_dqn and s.args.loss == "huber"
    assert s.args.learning_starts == 16  # a flight is short: capped unless asked
    assert s.epsilon == s.args.epsilon_end
    s = LearnSettings.from_bundle(
        bundle, **parse_overrides(["learning_starts=2", "epsilon=0.3", "n-step=2"])
    )
    assert (s.args.learning_starts, s.epsilon, s.args.n_step) == (2, 0.3, 2)
    with pytest.raises(ValueError, match="hidden_sizes"):
        LearnSettings.from_bundle(bundle, hidden_sizes=(4,))  # structural: not a learning knob
    with pytest.raises(ValueError, match="KEY one of"):
        parse_overrides(["no_such_setting=1"])
    with pytest.raises(ValueError, match="gamma must be of type float"):
        parse_overrides(["gamma=high"])


def test_replay_memory_agents_fill_independently_and_round_trip() -> None:
    mem = ReplayMemory(2, 3, 1)
    for i in range(4):
        mem.add_one(0, [float(i)], i, float(i), [float(i + 1)])
    mem.add_one(1, [9.0], 4, 9.0, [10.0])
    assert mem.size.tolist() == [3, 1] and mem.pos.tolist() == [1, 1]
    _, _, r, _ = mem.sample(64, torch.Generator().manual_seed(0))
    assert set(r[0].tolist()) <= {1.0, 2.0, 3.0} and set(r[1].tolist()) == {9.0}
    other = ReplayMemory(2, 3, 1)
    other.load_state_dict(mem.state_dict())
    assert other.size.tolist() == [3, 1]
    assert torch.equal(other.rewards, mem.rewards)


def test_offline_learner_is_seeded() -> None:
    args = make_args("paper", batch_size=8, learning_starts=8, seed=5)
    runs = []
    for _ in range(2):
        torch.manual_seed(args.seed)
        td = TDLearner(args, 2, 2)
        obs = torch.rand((2, 16, 2), generator=torch.Generator().manual_seed(1))
        td.memory.add(obs, torch.zeros((2, 16), dtype=torch.int64), torch.ones((2, 16)), obs)
        for _ in range(5):
            assert td.update()
        runs.append(td.numpy_weights()[0][0])
    np.testing.assert_array_equal(runs[0], runs[1])


def test_a_bundle_is_fine_tuned_on_its_own_reward(tmp_path: Path) -> None:
    """In-loop and from-runs learning keep the bundle's training reward (the controller scores
    the recorded stages with it, tests/test_learning.py); an unknown reward is refused."""
    import json

    bundle = load_bundle(_bundle(tmp_path, reward="rate-change"))
    assert LearnSettings.from_bundle(bundle).args.reward == "rate-change"
    doc = json.loads((bundle.path / "policy.json").read_text())
    doc["training"]["reward"] = "bogus"
    (bundle.path / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"training\.reward = 'bogus'"):
        LearnSettings.from_bundle(load_bundle(bundle.path))


def test_shared_weights_train_one_mlp_for_every_uav(tmp_path: Path) -> None:
    """`share_weights`: one set of parameters, trained by every UAV's transitions (an update on
    agent 1's data alone moves agent 0's Q-values too), exported as equal per-UAV copies; a
    bundle whose UAVs differ cannot start a shared run, one with equal UAVs can."""
    args = make_args("paper", batch_size=8, learning_starts=8, seed=5, share_weights=True)
    torch.manual_seed(args.seed)
    td = TDLearner(args, 3, 2)
    assert all(p.shape[0] == 1 for p in td.q_net.parameters())
    probe = torch.rand((3, 4, 2), generator=torch.Generator().manual_seed(2))
    q = td.q_net(probe)
    # the same observation gives the same Q-values whichever UAV holds it
    torch.testing.assert_close(q[0], td.q_net(probe[[0, 0, 0]])[1])
    obs = torch.rand((3, 16, 2), generator=torch.Generator().manual_seed(1))
    rewards = torch.zeros((3, 16))
    rewards[1] = 5.0  # only agent 1's transitions carry a reward
    td.memory.add(obs, torch.zeros((3, 16), dtype=torch.int64), rewards, obs)
    for _ in range(5):
        assert td.update()
    assert not torch.allclose(td.q_net(probe)[0], q[0])
    weights = td.numpy_weights()
    for w, b in weights:
        assert w.shape[0] == 3 and np.array_equal(w[0], w[2]) and np.array_equal(b[0], b[1])
    # a per-UAV learner with these copies computes exactly the shared one's Q-values
    per_uav = TDLearner(make_args("paper", seed=5), 3, 2)
    per_uav.q_net.load_agent_weights(weights)
    torch.testing.assert_close(per_uav.q_net(probe), td.q_net(probe))
    path = _bundle(tmp_path)  # random weights, different per UAV
    spec = load_bundle(path).observation
    shared = TDLearner(make_args("paper", share_weights=True), 2, 2)
    with pytest.raises(ValueError, match="different weights"):
        shared.load_bundle_weights(str(path), spec)


def test_a_bundle_starts_a_run_whose_encoding_extends_its_own(tmp_path: Path) -> None:
    """`ego` v3 appends the move gains to `ego` v2: a v2 bundle starts a v3 run with zero
    weights on the new inputs, so the start acts exactly as the bundle did; an observation
    that is not an extension (other parameters) is refused, naming both."""
    from uavctl.policy.bundle import NetworkSpec, save_bundle
    from uavctl.policy.observation import ObservationSpec
    from uavctl.scenario import load_scenario
    from uavctl.train.td import observation_extension

    scenario = load_scenario("scenarios/small.toml")
    v2 = ObservationSpec.for_scenario("ego", 2, scenario)
    v3 = ObservationSpec.for_scenario("ego", 3, scenario)
    assert observation_extension(v2, v3) == 5 and observation_extension(v3, v3) == 0
    assert observation_extension(v3, v2) is None
    other = ObservationSpec.for_scenario("ego", 3, scenario, patch_cells=5)
    assert observation_extension(v2, other) is None
    net = NetworkSpec(scenario.n_uavs, v2.obs_dim, (8,), 5, "relu")
    rng = np.random.default_rng(4)
    weights = [
        (rng.normal(size=(net.n_agents, a, b)).astype(np.float32),
         rng.normal(size=(net.n_agents, b)).astype(np.float32))
        for a, b in net.layer_shapes()
    ]  # fmt: skip
    path = save_bundle(tmp_path / "v2", net, v2, weights, {"step_m": scenario.uav_step_m})
    args = make_args("dqn-grid", hidden_sizes=(8,))
    learner = TDLearner(args, scenario.n_uavs, v3.obs_dim)
    learner.load_bundle_weights(str(path), v3)
    obs3 = torch.rand((scenario.n_uavs, 6, v3.obs_dim), generator=torch.Generator().manual_seed(3))
    parent = TDLearner(args, scenario.n_uavs, v2.obs_dim)
    parent.load_bundle_weights(str(path), v2)
    with torch.no_grad():
        torch.testing.assert_close(learner.q_net(obs3), parent.q_net(obs3[..., : v2.obs_dim]))
        torch.testing.assert_close(learner.target_net(obs3), learner.q_net(obs3))
    with pytest.raises(ValueError, match="is not the run's"):
        TDLearner(args, scenario.n_uavs, other.obs_dim).load_bundle_weights(str(path), other)
    # `--anchor-weight` with `--init-bundle`: the anchor is the starting (padded) weights, and
    # a checkpoint's state carries it
    anchored = TDLearner(make_args("dqn-grid", hidden_sizes=(8,), anchor_weight=2.0),
                         scenario.n_uavs, v3.obs_dim)  # fmt: skip
    assert learner.anchor_net is None  # anchor_weight 0: none kept
    anchored.load_bundle_weights(str(path), v3)
    with torch.no_grad():
        torch.testing.assert_close(anchored.anchor_net(obs3), learner.q_net(obs3))
    assert "anchor_net" in anchored.state_dict()
