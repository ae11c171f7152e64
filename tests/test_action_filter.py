"""A bundle's `gain-margin` action filter and `uavctl bundle guard`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.bundle_helpers import random_bundle
from uavctl.netmodel.mobility import MOVES
from uavctl.planners import make_planner, planning_context
from uavctl.policy import ObservationSpec, load_bundle
from uavctl.policy.action_filter import ActionFilterError, GainMargin
from uavctl.policy.bundle import BundleError
from uavctl.scenario import load_scenario
from uavctl.train.export import guard_bundle

SCENARIO = "scenarios/paper.toml"


def _spec(version: int = 3) -> ObservationSpec:
    return ObservationSpec.for_scenario("ego", version, load_scenario(SCENARIO))


def _bundle(path: Path, version: int = 3, seed: int = 0) -> Path:
    return random_bundle(path, seed, (8,), ("ego", version), results={"mean_sum_rate_bps": 1.0})


def _gain_slice(spec: ObservationSpec) -> slice:
    start = 0
    for c in spec.components:
        if c.name == "move_gain":
            return slice(start, start + c.size)
        start += c.size
    raise AssertionError("no move_gain")


def test_the_margin_is_in_points_of_the_sum_rate() -> None:
    spec = _spec()
    margin = GainMargin.for_observation(0.5, spec)
    obs = np.zeros((2, spec.obs_dim), np.float32)
    # gains on the observation's scale: 100 × relative change / 10, so 0.1 = +1 % of the sum rate
    obs[0, _gain_slice(spec)] = [0.10, 0.06, 0.049, -0.3, 0.0]  # best +1 %: keep ≥ +0.5 %
    obs[1, _gain_slice(spec)] = [-0.2, -0.2, -0.2, -0.2, -0.2]  # all equal: all allowed
    allowed = margin.allowed(obs)
    assert allowed[0].tolist() == [True, True, False, False, False]
    assert allowed[1].all()
    q = np.array([[0, 1, 9, 9, 9], [5, 4, 3, 2, 1]], np.float32)
    assert margin.choose(q, obs).tolist() == [1, 0]  # the best Q among the allowed


def test_the_filter_needs_the_move_gains_and_a_positive_margin() -> None:
    with pytest.raises(ActionFilterError, match="'move_gain'"):
        GainMargin.for_observation(0.5, _spec(version=2))
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ActionFilterError, match="max_loss_pct"):
            GainMargin.for_observation(bad, _spec())
    for doc in ({"kind": "gain-margin"}, {"kind": "x", "max_loss_pct": 1}, [1]):
        with pytest.raises(ActionFilterError, match="action_filter"):
            GainMargin.from_json(doc, _spec())
    with pytest.raises(ActionFilterError, match="unknown key"):
        GainMargin.from_json({"kind": "gain-margin", "max_loss_pct": 1, "extra": 2}, _spec())


def test_guard_writes_a_filtered_copy_with_empty_results(tmp_path: Path) -> None:
    src = _bundle(tmp_path / "src")
    out = guard_bundle(src, tmp_path / "guarded", 0.5, ["uavctl", "bundle", "guard"])
    guarded, plain = load_bundle(out, n_uavs=4), load_bundle(src)
    assert guarded.action_filter == GainMargin.for_observation(0.5, guarded.observation)
    assert guarded.metadata["results"] == {}  # measured afterwards, never copied
    assert guarded.metadata["derived_from"]["command"] == ["uavctl", "train", "--seed", "0"]
    for (w, b), (w0, b0) in zip(guarded.weights, plain.weights, strict=True):
        np.testing.assert_array_equal(w, w0)
        np.testing.assert_array_equal(b, b0)
    rng = np.random.default_rng(3)
    spec = guarded.observation
    for _ in range(20):
        obs = rng.uniform(-0.5, 0.5, (4, spec.obs_dim)).astype(np.float32)
        q = plain.q_values(obs)
        acts = guarded.act(obs)
        allowed = guarded.action_filter.allowed(obs)  # type: ignore[union-attr]
        assert allowed[np.arange(4), acts].all()
        np.testing.assert_array_equal(acts, np.argmax(np.where(allowed, q, -np.inf), axis=1))
    obs = rng.uniform(-0.5, 0.5, (4, spec.obs_dim)).astype(np.float32)
    wide = guard_bundle(src, tmp_path / "wide", 1000.0)  # every move allowed: the plain policy
    np.testing.assert_array_equal(load_bundle(wide).act(obs), plain.act(obs))


def test_guard_refuses_what_it_cannot_guard(tmp_path: Path) -> None:
    v2 = _bundle(tmp_path / "v2", version=2)
    with pytest.raises(BundleError, match="move_gain"):
        guard_bundle(v2, tmp_path / "out_v2", 0.5)
    src = _bundle(tmp_path / "src")
    once = guard_bundle(src, tmp_path / "once", 0.5)
    with pytest.raises(BundleError, match="set already"):
        guard_bundle(once, tmp_path / "twice", 0.5)
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError):
        guard_bundle(src, tmp_path / "taken", 0.5)
    assert (tmp_path / "taken" / "keep.txt").read_text() == "mine"


def test_a_bad_filter_in_policy_json_names_the_field(tmp_path: Path) -> None:
    out = guard_bundle(_bundle(tmp_path / "src"), tmp_path / "g", 0.5)
    pj = out / "policy.json"
    doc = json.loads(pj.read_text())
    doc["action_filter"]["max_loss_pct"] = "half"
    pj.write_text(json.dumps(doc))
    with pytest.raises(BundleError, match=r"policy\.json: field action_filter\.max_loss_pct"):
        load_bundle(out)


def test_a_guarded_shipped_policy_never_gives_up_more_than_the_margin(tmp_path: Path) -> None:
    """The real `dqn-gain` bundle, guarded, flown by the `dqn` planner on a paper walk: every
    UAV's move is within the margin of its best move alone, re-scored here by the network model."""
    from uavctl.policy.observation import move_gains

    scenario = load_scenario(SCENARIO)
    out = guard_bundle("policies/dqn-gain", tmp_path / "g", 0.5)
    context = planning_context(scenario)
    planner = make_planner(f"dqn:{out}", context, scenario)
    spec = load_bundle(out).observation_for(scenario)
    walk = scenario.ue_trajectory(60, 1)
    uav = np.asarray(load_bundle(out).initial_uav_xy_m)
    planner.reset(uav)
    worst_loss_pct = 0.0
    for t in range(len(walk)):
        gains = move_gains(spec, uav[None], walk[t][None])[0] * 10.0  # points of the sum rate
        planned = planner.plan(walk[t], uav, t)
        step = np.rint((planned - uav) / scenario.uav_step_m)
        moved = [int(np.flatnonzero((s == MOVES).all(axis=1))[0]) for s in step]
        loss = gains.max(axis=1) - gains[np.arange(len(moved)), moved]
        worst_loss_pct = max(worst_loss_pct, float(loss.max()))
        uav = planned
    assert worst_loss_pct <= 0.5 + 1e-6


def test_bundle_guard_cli(tmp_path: Path) -> None:
    src = _bundle(tmp_path / "src")
    out = tmp_path / "g"
    cmd = [sys.executable, "-m", "uavctl", "bundle", "guard", str(src)]
    cmd += ["--max-loss-pct", "0.5", "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    doc = json.loads((out / "policy.json").read_text())
    assert doc["action_filter"] == {"kind": "gain-margin", "max_loss_pct": 0.5}
    assert doc["command"][:3] == ["uavctl", "bundle", "guard"]
    again = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert again.returncode == 2 and "exists" in again.stderr
    listing = subprocess.run(
        [
            sys.executable,
            "-m",
            "uavctl",
            "bundle",
            "guard",
            str(out),
            "--max-loss-pct",
            "1",
            "--out",
            str(tmp_path / "g2"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert listing.returncode == 2 and "set already" in listing.stderr


def test_training_within_the_filter_uses_the_same_rule() -> None:
    """`masked_argmax` (torch, the trainer's) picks what `GainMargin.choose` (numpy, the
    bundle's) picks; a learner with the margin takes its greedy moves and its TD target's max
    among the allowed moves only."""
    import torch

    from uavctl.train.dqn import make_args
    from uavctl.train.td import TDLearner, masked_argmax

    spec = _spec()
    guard = GainMargin.for_observation(0.5, spec)
    rng = np.random.default_rng(4)
    obs = rng.uniform(-0.2, 0.2, (4, 64, spec.obs_dim)).astype(np.float32)
    q = rng.normal(size=(4, 64, 5)).astype(np.float32)
    torch_pick = masked_argmax(
        torch.from_numpy(q), torch.from_numpy(obs), (guard.gain_start, guard.margin)
    )
    for a in range(4):
        np.testing.assert_array_equal(torch_pick[a].numpy(), guard.choose(q[a], obs[a]))
    assert (masked_argmax(torch.from_numpy(q), torch.from_numpy(obs), None).numpy()
            == q.argmax(-1)).all()  # fmt: skip

    args = make_args("paper", batch_size=8, learning_starts=8, seed=5, gamma=0.9)
    s2 = torch.zeros((1, 8, spec.obs_dim))
    s2[..., guard.gain_start : guard.gain_start + 5] = torch.tensor([0.1, 0.1, -0.5, -0.5, 0.1])

    def one_update(gain_margin: tuple[int, float] | None) -> tuple[float, torch.Tensor]:
        torch.manual_seed(0)
        td = TDLearner(args, 1, spec.obs_dim)
        last = td.target_net.n_layers - 1
        with torch.no_grad():  # Q = the last bias: the disallowed moves 2 and 3 rate highest
            for p in td.target_net.parameters():
                p.zero_()
            getattr(td.target_net, f"b{last}").copy_(torch.tensor([[1.0, 2.0, 9.0, 9.0, 0.0]]))
            td.q_net.load_state_dict(td.target_net.state_dict())
        td.gain_margin = gain_margin
        greedy = td.greedy(s2)
        td.memory.add(s2, torch.zeros((1, 8), dtype=torch.int64), torch.zeros((1, 8)), s2)
        assert td.update()
        return td.last_loss, greedy

    within, greedy_within = one_update((guard.gain_start, guard.margin))
    free, greedy_free = one_update(None)
    assert (greedy_within == 1).all() and (greedy_free == 2).all()
    # the TD error of Q(s, 0) = 1 against r + γ·Q(s2, a*): 0.9 · 2 within the filter, 0.9 · 9
    # without (MSE, the paper preset's loss)
    assert within == pytest.approx((1.0 - 0.9 * 2.0) ** 2, rel=1e-5)
    assert free == pytest.approx((1.0 - 0.9 * 9.0) ** 2, rel=1e-5)


def test_an_ensemble_of_guarded_bundles_acts_within_their_filter(tmp_path: Path) -> None:
    """`dqn-ensemble` keeps the filter its members share (it acts as their merged, guarded
    bundle would) and refuses members whose filters differ, naming the field."""
    scenario = load_scenario(SCENARIO)
    context = planning_context(scenario)
    guarded = [
        guard_bundle(_bundle(tmp_path / f"m{k}", seed=k), tmp_path / f"g{k}", 0.5) for k in range(2)
    ]
    planner = make_planner(f"dqn-ensemble:{guarded[0]},{guarded[1]}", context, scenario)
    lead = load_bundle(guarded[0])
    members = [load_bundle(g) for g in guarded]
    spec = lead.observation_for(scenario)
    walk = scenario.ue_trajectory(6, 1)
    uav = np.array([[1000.0, 1000.0], [4000.0, 1000.0], [1000.0, 4000.0], [4000.0, 4000.0]])
    planner.reset(uav)
    from uavctl.policy import UEHistory

    history = UEHistory(spec.past_instants)
    for t in range(len(walk)):
        obs = history.encode(spec, uav, walk[t], t)
        q = np.mean([m.q_values(obs) for m in members], axis=0)
        want = lead.action_filter.choose(q, obs)  # type: ignore[union-attr]
        planned = planner.plan(walk[t], uav, t)
        np.testing.assert_array_equal(planner.chosen_actions(), want)
        uav = planned
    with pytest.raises(BundleError, match="field action_filter"):
        make_planner(f"dqn-ensemble:{guarded[0]},{tmp_path / 'm1'}", context, scenario)
