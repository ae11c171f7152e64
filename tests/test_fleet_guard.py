"""`ego-set` v2 (move gains on the paper fleet's scale) and a guarded deep-set bundle."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.test_fleet_policy import RANGES, _bundle
from uavctl.netmodel.mobility import MOVES, STAY
from uavctl.netmodel.reward import RATE_CHANGE_CLIP, fleet_scaled, rate_change_reward
from uavctl.planners import make_planner, planning_context
from uavctl.policy import BundleError, ObservationSpec, encode_observation, load_bundle
from uavctl.policy.deepset import DeepSetSpec, init_weights
from uavctl.scenario import load_scenario
from uavctl.train.export import guard_bundle


@pytest.fixture(scope="module")
def large():
    return load_scenario("scenarios/large.toml")


def _v1_bundle(tmp_path: Path, large) -> Path:
    obs = ObservationSpec.for_scenario("ego-set", 1, large)
    net = DeepSetSpec.for_observation(obs)
    assert net.unread_dim == 0
    return _bundle(tmp_path, net, obs, init_weights(net, 3), RANGES)


def test_fleet_scaled_puts_a_fleet_on_the_paper_fleets_scale() -> None:
    change = np.array([-3.0, -0.2, 0.0, 0.5, 4.0])
    np.testing.assert_array_equal(fleet_scaled(change, 4), change)
    np.testing.assert_allclose(fleet_scaled(change, 16), [-10.0, -0.8, 0.0, 2.0, 10.0])


def test_ego_set_v2_is_v1_and_the_fleet_scaled_move_gains(large) -> None:
    v1 = ObservationSpec.for_scenario("ego-set", 1, large)
    v2 = ObservationSpec.for_scenario("ego-set", 2, large)
    assert v2.obs_dim == v1.obs_dim + 5
    assert [c.name for c in v2.components][-1] == "move_gain"
    ue = large.ue_trajectory(2, walk_seed=1)[0]
    uav = np.random.default_rng(0).uniform(0, large.width_m, (large.n_uavs, 2))
    o1 = encode_observation(v1, uav, ue, 3)
    o2 = encode_observation(v2, uav, ue, 3)
    np.testing.assert_array_equal(o2[:, : v1.obs_dim], o1)
    # each UAV's five moves scored alone, the others in place, × M/4 on the reward's scale
    net = large.network()
    from uavctl.netmodel.network import sum_rate_batch

    want = np.empty((large.n_uavs, 5))
    for j in range(large.n_uavs):
        layouts = np.repeat(uav[None], 5, axis=0)
        layouts[:, j] = np.clip(uav[j] + MOVES * large.uav_step_m, 0.0, large.width_m)
        rates = sum_rate_batch(net, ue, layouts)
        want[j] = fleet_scaled(rate_change_reward(rates[STAY], rates), large.n_uavs)
    np.testing.assert_allclose(o2[:, v1.obs_dim :], want / RATE_CHANGE_CLIP, atol=1e-6)


def test_guarding_a_deep_set_reads_v2_and_skips_the_gains(tmp_path: Path, large) -> None:
    src = _v1_bundle(tmp_path, large)
    out = guard_bundle(src, tmp_path / "guard", 0.25)
    doc = json.loads((out / "policy.json").read_text())
    assert doc["observation"]["version"] == 2
    assert doc["network"]["unread_dim"] == 5 and doc["network"]["obs_dim"] == 133
    assert doc["trained_ranges"] == RANGES
    assert (out / "weights.safetensors").read_bytes() == (src / "weights.safetensors").read_bytes()
    source = load_bundle(src, n_uavs=16)
    guarded = load_bundle(out, n_uavs=16)
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(16, 133)).astype(np.float32)
    # the network reads the v1 values only: the same Q-values whatever the gains say
    np.testing.assert_array_equal(guarded.q_values(obs), source.q_values(obs[:, :128]))
    gains = obs[:, 128:]
    allowed = gains >= gains.max(axis=1, keepdims=True) - 0.025
    acts = guarded.act(obs)
    assert allowed[np.arange(16), acts].all()
    want = np.argmax(np.where(allowed, source.q_values(obs[:, :128]), -np.inf), axis=1)
    np.testing.assert_array_equal(acts, want)


def test_a_deep_set_whose_unread_dim_does_not_fit_is_refused(tmp_path: Path, large) -> None:
    out = guard_bundle(_v1_bundle(tmp_path, large), tmp_path / "guard", 0.25)
    doc = json.loads((out / "policy.json").read_text())
    doc["network"]["unread_dim"] = 0
    doc["network"]["obs_dim"] = 128
    (out / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match="network"):
        load_bundle(out)


def test_a_guarded_fleet_policy_flies_large_within_its_margin(tmp_path: Path, large) -> None:
    """The `dqn:` planner of the guarded shipped `dqn-fleet` on 16 UAVs: no UAV takes a move
    that gives up more than the margin (× 4/M of the sum rate) against its best move."""
    out = guard_bundle("policies/dqn-fleet", tmp_path / "guard", 0.25)
    ctx = planning_context(large)
    planner = make_planner(f"dqn:{out}", ctx, large)
    net = large.network()
    from uavctl.netmodel.network import MoveScorer

    traj = large.ue_trajectory(4, walk_seed=1)
    uav = np.random.default_rng(2).uniform(0.0, large.width_m, (large.n_uavs, 2))
    for t in range(4):
        nxt = planner.plan(traj[t], uav, t)
        acts = planner.chosen_actions()
        area = (large.width_m, large.height_m)
        rates = MoveScorer(net, traj[t], uav, MOVES * large.uav_step_m, area).rates_alone(STAY)
        rel_pct = 100.0 * (rates - rates[:, STAY : STAY + 1]) / rates[:, STAY : STAY + 1]
        scaled = rel_pct * large.n_uavs / 4
        taken = scaled[np.arange(large.n_uavs), acts]
        assert (taken >= scaled.max(axis=1) - 0.25 - 1e-4).all()
        uav = nxt


def test_demo_flies_the_fleet_policy_where_the_default_cannot(large, capsys) -> None:
    from uavctl.commands.demo import DEFAULT_POLICY, FLEET_POLICY, default_planner

    assert default_planner(load_scenario("scenarios/paper.toml")) == f"dqn:{DEFAULT_POLICY}"
    assert default_planner(large) == f"dqn:{FLEET_POLICY}"
    said = capsys.readouterr().out
    assert f"dqn:{DEFAULT_POLICY}" in said and "16" in said and f"flying dqn:{FLEET_POLICY}" in said


def _moves_flown(bundle: str, scenario, instants: int = 3) -> list[np.ndarray]:
    planner = make_planner(f"dqn:{bundle}", planning_context(scenario), scenario)
    traj = scenario.ue_trajectory(instants, walk_seed=1)
    uav = np.random.default_rng(2).uniform(0.0, scenario.width_m, (scenario.n_uavs, 2))
    out = []
    for t in range(instants):
        uav = planner.plan(traj[t], uav, t)
        out.append(planner.chosen_actions())
    return out


def test_a_budgeted_guard_filters_under_its_budget_and_flies_the_network_above(
    tmp_path: Path, large, monkeypatch
) -> None:
    """16 UAVs × 5 × 5000 UEs = 400 000 scored links: under a budget of 400 000 the bundle
    moves as the unbudgeted guard, under 399 999 as the unfiltered network, without scoring."""
    plain = guard_bundle("policies/dqn-fleet", tmp_path / "g", 0.25)
    under = guard_bundle("policies/dqn-fleet", tmp_path / "u", 0.25, max_scored_links=400_000)
    over = guard_bundle("policies/dqn-fleet", tmp_path / "o", 0.25, max_scored_links=399_999)
    doc = json.loads((over / "policy.json").read_text())
    assert doc["action_filter"] == {
        "kind": "gain-margin", "max_loss_pct": 0.25, "max_scored_links": 399_999,
    }  # fmt: skip
    guarded, network = _moves_flown(str(plain), large), _moves_flown("policies/dqn-fleet", large)
    assert any((g != n).any() for g, n in zip(guarded, network, strict=True))  # the filter acts
    for a, b in zip(_moves_flown(str(under), large), guarded, strict=True):
        np.testing.assert_array_equal(a, b)

    import uavctl.policy.observation as observation

    def no_scoring(*args, **kwargs):
        raise AssertionError("the moves were scored above the budget")

    monkeypatch.setattr(observation, "move_gains", no_scoring)
    for a, b in zip(_moves_flown(str(over), large), network, strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(AssertionError, match="scored"):
        _moves_flown(str(under), large, 1)  # under the budget it does score


def test_a_budget_is_refused_where_the_network_reads_the_gains(tmp_path: Path) -> None:
    with pytest.raises(BundleError, match="does not read the move gains"):
        guard_bundle("policies/dqn-gain-ens", tmp_path / "x", 0.5, max_scored_links=10)
    assert not (tmp_path / "x").exists()
    # the same budget written into an ego v3 bundle by hand is refused on load, naming the field
    src = Path("policies/dqn-gain-guard")
    edited = tmp_path / "edited"
    edited.mkdir()
    for f in src.iterdir():
        (edited / f.name).write_bytes(f.read_bytes())
    doc = json.loads((edited / "policy.json").read_text())
    doc["action_filter"]["max_scored_links"] = 10
    (edited / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match=r"action_filter\.max_scored_links = 10"):
        load_bundle(edited)


@pytest.mark.parametrize("value", [0, -5, 2.5, True, "100"])
def test_a_malformed_budget_names_the_field(tmp_path: Path, value) -> None:
    out = guard_bundle("policies/dqn-fleet", tmp_path / "g", 0.25, max_scored_links=1000)
    doc = json.loads((out / "policy.json").read_text())
    doc["action_filter"]["max_scored_links"] = value
    (out / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match=r"action_filter\.max_scored_links = "):
        load_bundle(out)


def test_the_torch_path_of_a_guarded_bundle_keeps_its_filter(large) -> None:
    """`bundle.torch_policy()` moves as `bundle.act`: greedy within the gain margin, also on the
    UAVs whose unfiltered greedy move the filter forbids (there are some on these instants)."""
    path = "policies/dqn-fleet-distil-guard"
    bundle = load_bundle(path, n_uavs=large.n_uavs, n_ues=large.n_ues, area_m=(large.width_m,) * 2)
    assert bundle.action_filter is not None
    planner = make_planner(f"dqn:{path}", planning_context(large), large)
    torch_path = bundle.torch_policy("cpu")
    traj = large.ue_trajectory(6, walk_seed=1)
    uav = np.random.default_rng(4).uniform(0.0, large.width_m, (large.n_uavs, 2))
    blocked = 0
    for t in range(6):
        obs = planner.observation(uav, traj[t], t)
        q = bundle.q_values(obs)
        np.testing.assert_allclose(torch_path.q_values(obs), q, rtol=1e-4, atol=1e-5)
        filtered = bundle.act(obs)
        np.testing.assert_array_equal(torch_path.act(obs), filtered)
        blocked += int((np.argmax(q, axis=1) != filtered).sum())
        uav = planner.apply_actions(uav, filtered)
    assert blocked > 0
