"""Flight-in-the-loop learning: `run --learn` over real flight_sim vehicles, `train --from-runs`.

One flight (module fixture, airborne JSBSim vehicles on loopback UDP) serves every test: the run
learns online and writes a bundle; `from_runs` must rebuild its transitions exactly.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from tests.controller.flight_helpers import (
    E2E_SCENARIO,
    RUN_TIMEOUT_S,
    needs_flight_sim,
    run_args,
    sim,
)
from uavctl.netmodel.reward import paper_reward, rate_change_reward
from uavctl.policy import (
    NetworkSpec,
    ObservationSpec,
    encode_observation,
    load_bundle,
    save_bundle,
)
from uavctl.recording import load_run, sha256_file
from uavctl.scenario import load_scenario

INSTANTS = 8
MIN_SETPOINT_RATE_HZ = 10.0
LEARN_SET = [
    "learning_starts=2",  # tiny flight: learn from the second transition on
    "updates_per_instant=20",
    "batch_size=8",
    "epsilon=0.3",
]


def make_e2e_bundle(path: Path, reward: str = "rate-change") -> Path:
    """A random-weight `xy` bundle that fits e2e.toml (2 UAVs), with paper training settings and
    `reward` (the shipped defaults learn with `rate-change`)."""
    from uavctl.train.dqn import make_args

    scenario = load_scenario(E2E_SCENARIO)
    spec = ObservationSpec.for_scenario("xy", 1, scenario)
    net = NetworkSpec(scenario.n_uavs, spec.obs_dim, (10,))
    rng = np.random.default_rng(0)
    weights = [
        (
            rng.uniform(-0.5, 0.5, (net.n_agents, n_in, n_out)).astype(np.float32),
            rng.uniform(-0.5, 0.5, (net.n_agents, n_out)).astype(np.float32),
        )
        for n_in, n_out in net.layer_shapes()
    ]
    meta = {
        "preset": "paper",
        "step_m": scenario.uav_step_m,
        "scenario": {"name": scenario.name, "content_hash": scenario.content_hash},
        "initial_uav_xy_m": [[700.0, 700.0], [800.0, 700.0]],  # the launch points: no transit
        "training": {**asdict(make_args("paper")), "reward": reward},
    }
    return save_bundle(path, net, spec, weights, meta)


@pytest.fixture(scope="module")
def learned_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("learn")
    bundle = make_e2e_bundle(tmp / "parent")
    out, learned = tmp / "run", tmp / "learned"
    extra = ["--learn", "--learn-every-k", "3", "--learn-out", str(learned)]
    for item in LEARN_SET:
        extra += ["--learn-set", item]
    with sim(tmp, airborne_alt_m=120.0) as s:
        proc = subprocess.run(
            run_args(s.urls, out, *extra, planner=f"dqn:{bundle}", instants=INSTANTS),
            capture_output=True,
            text=True,
            timeout=RUN_TIMEOUT_S,
        )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {"parent": bundle, "run": out, "learned": learned, "tmp": tmp}


def test_learned_bundle_from_the_shipped_policy(tmp_path: Path) -> None:
    """The shipped bundle's metadata (it holds NaN) goes into a strict-JSON learned bundle."""
    from uavctl.train.online import LearnSettings, OnlineLearner

    parent = load_bundle("policies/paper-dqn")
    learner = OnlineLearner(parent, LearnSettings.from_bundle(parent), tmp_path / "b", tmp_path)
    try:
        obs = np.zeros((4, 2), np.float32)
        learner.add_transitions(0, obs, np.zeros(4), np.ones(4), obs, np.ones(4, bool))
        out = learner.save(1, final=True)
    finally:
        learner.close()
    bundle = load_bundle(out, n_uavs=4)
    assert bundle.metadata["provenance"]["flown_transitions"] == 4
    assert bundle.training_settings == parent.training_settings


def test_runtime_does_not_import_training_code() -> None:
    code = (
        "import sys, uavctl.controller, uavctl.planners.dqn, uavctl.commands.run\n"
        "bad = [m for m in sys.modules if m.startswith('uavctl.train') or m == 'torch']\n"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


@needs_flight_sim
@pytest.mark.slow
def test_run_learn_changes_weights_and_writes_a_bundle(learned_run: dict[str, Path]) -> None:
    parent = load_bundle(learned_run["parent"])
    learned = load_bundle(learned_run["learned"], n_uavs=2)
    changed = any(
        not np.array_equal(w0, w1)
        for (w0, _), (w1, _) in zip(parent.weights, learned.weights, strict=True)
    )
    assert changed
    prov = learned.metadata["provenance"]
    assert prov["parent"]["path"] == str(learned_run["parent"])
    assert prov["parent"]["weights_sha256"] == sha256_file(
        learned_run["parent"] / "weights.safetensors"
    )
    assert prov["runs"] == [str(learned_run["run"])]
    assert prov["final"] is True
    # two agents, one transition per consecutive pair of instants
    assert prov["flown_transitions"] == 2 * (INSTANTS - 1)
    assert prov["settings"]["updates_per_instant"] == 20
    assert prov["gradient_steps"] > 0
    # the setpoint stream kept its rate while learning
    record = load_run(learned_run["run"])
    for j in range(2):
        rates = record.column(f"uav{j}_setpoint_rate_hz")
        assert np.all(rates >= MIN_SETPOINT_RATE_HZ), rates
    with open(learned_run["run"] / "learning.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["instant"]) for r in rows] == list(range(INSTANTS - 1))
    assert any(r["bundle_written"] for r in rows)  # every K = 3 instants
    summary = json.loads((learned_run["run"] / "summary.json").read_text())
    assert summary["learning"]["transitions"] == 2 * (INSTANTS - 1)


@needs_flight_sim
@pytest.mark.slow
def test_from_runs_loads_the_flown_transitions_exactly(learned_run: dict[str, Path]) -> None:
    from uavctl.train.from_runs import load_transitions, train_from_runs

    parent = load_bundle(learned_run["parent"])
    data = load_transitions(learned_run["run"], parent)
    assert len(data) == 2 * (INSTANTS - 1)
    # 1) the transitions the online learner stored, bit for bit
    online = np.load(learned_run["run"] / "transitions.npz")
    order = np.lexsort((online["agent"], online["instant"]))
    for name in ("instant", "agent", "obs", "action", "reward", "next_obs"):
        np.testing.assert_array_equal(getattr(data, name), online[name][order], err_msg=name)
    # 2) independently from the recorded table: reported start positions, UEs, actions, rewards
    record = load_run(learned_run["run"])
    start = record.positions("start")
    for k in range(len(data)):
        t, j = int(data.instant[k]), int(data.agent[k])
        obs = encode_observation(parent.observation, start[t, :, :2], record.ue_xy_m[t], t)
        nxt = encode_observation(
            parent.observation, start[t + 1, :, :2], record.ue_xy_m[t + 1], t + 1
        )
        np.testing.assert_array_equal(data.obs[k], obs[j])
        np.testing.assert_array_equal(data.next_obs[k], nxt[j])
        row = record.rows[t]
        assert data.action[k] == int(row[f"uav{j}_action"])
        # the bundle's own reward (rate-change) of the recorded stages: j's move takes the sum
        # rate with UAVs 0..j−1 moved to that with 0..j moved
        stage = "sum_rate_before_moves_bps" if j == 0 else f"uav{j - 1}_sum_rate_after_move_bps"
        before = row[stage]
        after = row[f"uav{j}_sum_rate_after_move_bps"]
        want = rate_change_reward(float(before), float(after))
        assert data.reward[k] == np.float32(want)
        # and the recorded paper reward is the paper reward of the same stages
        assert float(row[f"uav{j}_reward"]) == paper_reward(float(before), float(after))
    assert np.any(data.reward != np.float32(0.0))
    # a paper-reward bundle learns from the recorded `uavN_reward`
    paper_parent = load_bundle(make_e2e_bundle(learned_run["tmp"] / "paper-parent", "paper"))
    paper_data = load_transitions(learned_run["run"], paper_parent)
    for k in range(len(paper_data)):
        t, j = int(paper_data.instant[k]), int(paper_data.agent[k])
        assert paper_data.reward[k] == np.float32(float(record.rows[t][f"uav{j}_reward"]))
    # fine-tune on it: a loadable bundle with provenance
    out = learned_run["tmp"] / "from-runs"
    result = train_from_runs(
        [learned_run["run"]],
        learned_run["parent"],
        out,
        gradient_steps=30,
        overrides={"learning_starts": 2},
    )
    bundle = load_bundle(result.out, n_uavs=2)
    prov = bundle.metadata["provenance"]
    assert prov["flown_transitions"] == len(data)
    assert prov["runs"][0]["path"] == str(learned_run["run"])
    assert prov["gradient_steps"] == 30


@needs_flight_sim
@pytest.mark.slow
def test_train_from_runs_cli(learned_run: dict[str, Path]) -> None:
    out = learned_run["tmp"] / "cli-bundle"
    cmd = [sys.executable, "-m", "uavctl", "train", "--from-runs", str(learned_run["run"])]
    cmd += ["--init", str(learned_run["learned"]), "--out", str(out), "--gradient-steps", "5"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    bundle = load_bundle(out)
    prov = bundle.metadata["provenance"]
    assert prov["parent"]["path"] == str(learned_run["learned"])
    assert prov["parent_provenance"]["kind"].startswith("online")  # the chain is kept


@needs_flight_sim
@pytest.mark.slow
def test_from_runs_refuses_a_run_without_the_stages_for_a_rate_change_bundle(
    learned_run: dict[str, Path],
) -> None:
    """A run recorded before format 3 carries the paper reward only: a rate-change bundle cannot
    learn from it, and says which column is missing."""
    import shutil

    from uavctl.recording import INSTANTS_CSV, RUN_JSON
    from uavctl.train.from_runs import RunTransitionsError, load_transitions

    old = learned_run["tmp"] / "format2-run"
    shutil.copytree(learned_run["run"], old)
    with open(old / INSTANTS_CSV, newline="") as fh:
        rows = list(csv.DictReader(fh))
    keep = [c for c in rows[0] if "sum_rate_before" not in c and "after_move" not in c]
    with open(old / INSTANTS_CSV, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keep, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    meta = json.loads((old / RUN_JSON).read_text())
    (old / RUN_JSON).write_text(json.dumps({**meta, "format_version": 2}))
    parent = load_bundle(learned_run["parent"])
    with pytest.raises(RunTransitionsError, match="no sum_rate_before_moves_bps"):
        load_transitions(old, parent)


def _zero_v3_bundle(path: Path, scenario_path: Path) -> Path:
    from uavctl.policy.bundle import NetworkSpec

    scenario = load_scenario(scenario_path)
    obs = ObservationSpec.for_scenario("ego", 3, scenario)
    net = NetworkSpec(scenario.n_uavs, obs.obs_dim, (4,), 5, "relu")
    weights = [
        (
            np.zeros((net.n_agents, n_in, n_out), np.float32),
            np.zeros((net.n_agents, n_out), np.float32),
        )
        for n_in, n_out in net.layer_shapes()
    ]
    return save_bundle(path, net, obs, weights, {"step_m": scenario.uav_step_m})


@needs_flight_sim
@pytest.mark.slow
def test_from_runs_scores_the_moves_of_an_ego_v3_bundle_on_the_scenario_flown(
    learned_run: dict[str, Path],
) -> None:
    """`ego` v3 encodes each move's gain with the network model: from-runs rebuilds it from the
    run's scenario copy, so the observations are those the planner encodes on that scenario,
    and a copy that is not the scenario flown is refused with the hash it should have."""
    import re
    import shutil

    from uavctl.policy import UEHistory
    from uavctl.recording import SCENARIO_COPY
    from uavctl.train.from_runs import RunTransitionsError, load_transitions

    bundle = load_bundle(_zero_v3_bundle(learned_run["tmp"] / "v3", E2E_SCENARIO))
    data = load_transitions(learned_run["run"], bundle)
    assert len(data) == 2 * (INSTANTS - 1)
    record = load_run(learned_run["run"])
    start = record.positions("start")
    spec = bundle.observation_for(load_scenario(E2E_SCENARIO))
    history = UEHistory(spec.past_instants)
    want = [history.encode(spec, start[t, :, :2], record.ue_xy_m[t], t) for t in range(INSTANTS)]
    for k in range(len(data)):
        t, j = int(data.instant[k]), int(data.agent[k])
        np.testing.assert_array_equal(data.obs[k], want[t][j])
        np.testing.assert_array_equal(data.next_obs[k], want[t + 1][j])
    gains = data.obs[:, -5:]
    assert np.any(gains != 0.0)  # the move gains are there, not zeros
    # a run whose scenario copy is not the one flown
    other = learned_run["tmp"] / "other-scenario-run"
    shutil.copytree(learned_run["run"], other)
    text = (other / SCENARIO_COPY).read_text()
    assert "count = 60" in text
    (other / SCENARIO_COPY).write_text(text.replace("count = 60", "count = 61", 1))
    with pytest.raises(RunTransitionsError, match=r"is not run\.json scenario\.content_hash"):
        load_transitions(other, bundle)
    (other / SCENARIO_COPY).unlink()
    with pytest.raises(RunTransitionsError, match=f"no {re.escape(SCENARIO_COPY)}"):
        load_transitions(other, bundle)


def test_from_runs_encodes_a_forecast_bundle_as_it_flew(learned_run: dict[str, Path]) -> None:
    """A bundle with a UE forecast whose move gains stay on the present UEs: each recorded
    transition is the rest of the encoding on the forecast UEs (built here independently) and
    the gains on the UEs where they were."""
    from uavctl.policy import UEHistory
    from uavctl.policy.ue_forecast import UEForecast
    from uavctl.train.export import forecast_bundle
    from uavctl.train.from_runs import load_transitions

    v3 = _zero_v3_bundle(learned_run["tmp"] / "v3-forecast-src", E2E_SCENARIO)
    path = forecast_bundle(v3, learned_run["tmp"] / "v3-forecast", 2, 3, move_gains_on="present")
    bundle = load_bundle(path)
    data = load_transitions(learned_run["run"], bundle)
    assert len(data) == 2 * (INSTANTS - 1)
    record = load_run(learned_run["run"])
    start, ue = record.positions("start")[:, :, :2], record.ue_xy_m
    scenario = load_scenario(E2E_SCENARIO)
    spec = bundle.observation_for(scenario)
    gainless = spec.without_move_gains()
    forecaster = UEForecast(2, 3).forecaster((scenario.width_m, scenario.height_m))
    history = UEHistory(spec.past_instants)
    want = []
    for t in range(INSTANTS):
        rows = history.encode(gainless, start[t], forecaster.seen(t, ue[t]), t)
        want.append(np.concatenate([rows, spec.move_gains(start[t], ue[t]).astype(np.float32)], 1))
    assert forecaster.forecasts == INSTANTS - 3
    for k in range(len(data)):
        t, j = int(data.instant[k]), int(data.agent[k])
        np.testing.assert_array_equal(data.obs[k], want[t][j])
        np.testing.assert_array_equal(data.next_obs[k], want[t + 1][j])


def _fine_tune_drift(tmp_path: Path, anchor_weight: float) -> tuple[np.ndarray, float]:
    """Mean |Q − Q_parent| on a state off the data and one like it, and the last anchor loss,
    after 200 updates on a handful of transitions that always reward "stay"."""
    import torch

    from uavctl.train.online import FlownTransitionLearner, LearnSettings
    from uavctl.train.td import TDLearner

    parent = load_bundle(make_e2e_bundle(tmp_path / f"p{anchor_weight}"))
    settings = LearnSettings.from_bundle(
        parent, learning_starts=1, batch_size=8, anchor_weight=anchor_weight, learning_rate=1e-2
    )
    learner = FlownTransitionLearner(parent, settings)
    rng = np.random.default_rng(1)
    spec = parent.observation
    for t in range(6):  # a short flight in one corner, always rewarded for "stay"
        xy = rng.uniform(0.0, 100.0, (2, 2))
        obs = encode_observation(spec, xy, np.zeros((1, 2)), t)
        for j in range(2):
            learner.add(t, j, obs[j], 4, 1.0, obs[j])
    for _ in range(200):
        assert learner.update()
    probe = [encode_observation(spec, rng.uniform(0.0, 1400.0, (2, 2)), np.zeros((1, 2)), 0)]
    probe += [encode_observation(spec, rng.uniform(0.0, 100.0, (2, 2)), np.zeros((1, 2)), 0)]
    x = torch.as_tensor(np.stack(probe, axis=1))  # (agents, 2 states: off / on the data, D)
    start_net = TDLearner.from_bundle(parent, settings.args).q_net  # the parent's Q, fresh
    with torch.no_grad():
        drift = np.abs((learner.td.q_net(x) - start_net(x)).numpy()).mean(axis=(0, 2))
    return drift, learner.td.last_anchor_loss


def test_the_anchor_keeps_a_fine_tuned_q_near_its_parent(
    tmp_path: Path,
) -> None:
    free, free_anchor_loss = _fine_tune_drift(tmp_path, 0.0)
    anchored, anchor_loss = _fine_tune_drift(tmp_path, 10.0)
    assert np.isnan(free_anchor_loss) and np.isfinite(anchor_loss)
    # on states like the flown ones the TD loss pulls hardest: the anchor holds them; off them
    # it bounds how far the shared weights move (measured: 0.11 against 0.61, 0.13 against 0.23)
    assert anchored[1] < 0.3 * free[1], (anchored, free)
    assert anchored[0] < 0.8 * free[0], (anchored, free)


def test_a_negative_anchor_weight_is_refused(tmp_path: Path) -> None:
    from uavctl.train.online import FlownTransitionLearner, LearnSettings

    parent = load_bundle(make_e2e_bundle(tmp_path / "p"))
    with pytest.raises(ValueError, match=r"anchor_weight must be ≥ 0, got -1\.0"):
        FlownTransitionLearner(parent, LearnSettings.from_bundle(parent, anchor_weight=-1.0))
