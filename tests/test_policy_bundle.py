"""Policy bundles: round trip, loader rejections, ONNX parity, runtime/training separation."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from uavctl.policy import (
    BundleError,
    NetworkSpec,
    ObservationSpec,
    encode_observation,
    load_bundle,
    save_bundle,
)
from uavctl.policy.bundle import mlp_forward

M, W_M, H_M, T = 4, 5000.0, 5000.0, 500


def _random_weights(spec: NetworkSpec, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [
        (
            rng.normal(0, 0.5, (spec.n_agents, n_in, n_out)).astype(np.float32),
            rng.normal(0, 0.1, (spec.n_agents, n_out)).astype(np.float32),
        )
        for n_in, n_out in spec.layer_shapes()
    ]


def _make(tmp_path: Path, encoding: str = "grid", name: str = "b") -> tuple[Path, ObservationSpec]:
    obs = ObservationSpec(encoding, 1, M, W_M, H_M, T, grid_cells=4)
    net = NetworkSpec(M, obs.obs_dim, (16, 8), 5, "relu")
    path = save_bundle(tmp_path / name, net, obs, _random_weights(net), {"step_m": 50.0})
    return path, obs


def _observations(obs: ObservationSpec, n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(n):
        uav = rng.uniform(0, W_M, (M, 2))
        ue = rng.uniform(0, W_M, (50, 2))
        rows.append(encode_observation(obs, uav, ue, k % T))
    return np.stack(rows)  # (n, M, D)


def test_round_trip_same_actions(tmp_path: Path) -> None:
    path, obs = _make(tmp_path)
    bundle = load_bundle(path, n_uavs=M, obs_dim=obs.obs_dim)
    observations = _observations(obs, 200)
    w = _random_weights(bundle.network)
    for o in observations:
        expected = np.argmax(mlp_forward(w, "relu", o[:, None, :])[:, 0], axis=1)
        assert np.array_equal(bundle.act(o), expected)
    # the torch module of the trainer computes the same Q-values from the same tensors
    import torch

    from uavctl.train.dqn import make_agent_mlps

    net = make_agent_mlps(M, obs.obs_dim, (16, 8), 5, "relu")
    with torch.no_grad():
        for i, (wi, bi) in enumerate(w):
            getattr(net, f"w{i}").copy_(torch.as_tensor(wi))
            getattr(net, f"b{i}").copy_(torch.as_tensor(bi))
        q = net(torch.as_tensor(observations.transpose(1, 0, 2))).numpy()  # (M, n, 5)
    for k in range(0, len(observations), 17):
        np.testing.assert_allclose(bundle.q_values(observations[k]), q[:, k], rtol=1e-5, atol=1e-5)
    meta = json.loads((path / "policy.json").read_text())
    assert [a["name"] for a in meta["actions"]] == ["left", "right", "forward", "backward", "stay"]
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no temp dirs left


def test_save_replaces_atomically(tmp_path: Path) -> None:
    path, _ = _make(tmp_path)
    path2, _ = _make(tmp_path)  # same name: replaced, not merged
    assert path == path2 and load_bundle(path).n_uavs == M
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]


def test_rejects_corrupt_json(tmp_path: Path) -> None:
    path, _ = _make(tmp_path)
    (path / "policy.json").write_text("{not json")
    with pytest.raises(BundleError, match=r"policy\.json: corrupt JSON"):
        load_bundle(path)


def test_rejects_corrupt_weights(tmp_path: Path) -> None:
    path, _ = _make(tmp_path)
    data = bytearray((path / "weights.safetensors").read_bytes())
    data[-3] ^= 0xFF
    (path / "weights.safetensors").write_bytes(bytes(data))
    with pytest.raises(BundleError, match=r"weights\.safetensors: corrupt"):
        load_bundle(path)
    # a truncated file whose hash was recorded anyway: the safetensors parser refuses it
    import hashlib

    doc = json.loads((path / "policy.json").read_text())
    (path / "weights.safetensors").write_bytes(bytes(data[:40]))
    doc["weights"]["sha256"] = hashlib.sha256(bytes(data[:40])).hexdigest()
    (path / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match=r"weights\.safetensors: corrupt safetensors"):
        load_bundle(path)
    # no recorded hash: refused, naming the field (weights are never loaded unchecked)
    doc["weights"].pop("sha256")
    (path / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match=r"weights\.sha256 = None: missing"):
        load_bundle(path)


def test_rejects_unknown_encoding_version(tmp_path: Path) -> None:
    path, _ = _make(tmp_path)
    doc = json.loads((path / "policy.json").read_text())
    doc["observation"]["version"] = 99
    (path / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match=r"policy\.json: field observation.*version 99"):
        load_bundle(path)
    doc["observation"]["version"], doc["observation"]["encoding"] = 1, "lidar"
    (path / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match="unknown observation encoding 'lidar'"):
        load_bundle(path)


def test_rejects_wrong_uav_count_and_obs_size(tmp_path: Path) -> None:
    path, obs = _make(tmp_path)
    with pytest.raises(BundleError, match=r"policy\.json: field n_uavs = 4.*3 UAVs"):
        load_bundle(path, n_uavs=3)
    with pytest.raises(BundleError, match=r"field network\.obs_dim = \d+.*7 values"):
        load_bundle(path, n_uavs=M, obs_dim=7)
    bundle = load_bundle(path)
    with pytest.raises(BundleError, match=r"observations must be \(4, \d+\)"):
        bundle.act(np.zeros((4, obs.obs_dim + 1), np.float32))
    # a policy.json whose obs_dim disagrees with its own encoding is refused too
    doc = json.loads((path / "policy.json").read_text())
    doc["network"]["obs_dim"] = 3
    (path / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match=r"network\.obs_dim = 3 does not match"):
        load_bundle(path)


def test_rejects_missing_bundle(tmp_path: Path) -> None:
    with pytest.raises(BundleError, match="no such policy bundle"):
        load_bundle(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BundleError, match="missing"):
        load_bundle(tmp_path / "empty")


def test_onnx_matches_numpy_and_torch(tmp_path: Path) -> None:
    pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from uavctl.policy.onnx_export import OnnxPolicy

    obs = ObservationSpec("grid", 1, M, W_M, H_M, T, grid_cells=4)
    net = NetworkSpec(M, obs.obs_dim, (32, 32), 5, "relu")
    weights = _random_weights(net, seed=3)
    path = save_bundle(tmp_path / "o", net, obs, weights, {"step_m": 50.0}, write_onnx=True)
    bundle = load_bundle(path)
    onnx_policy = OnnxPolicy(path / "policy.onnx")
    observations = _observations(obs, 3000, seed=5)
    agree = sum(np.array_equal(onnx_policy.act(o), bundle.act(o)) for o in observations)
    assert agree == len(observations)  # identical greedy actions on 3000 × 4 observations
    np.testing.assert_allclose(
        onnx_policy.q_values(observations[0]),
        bundle.q_values(observations[0]),
        rtol=1e-5,
        atol=1e-5,
    )


def test_observation_shapes_and_range() -> None:
    spec = ObservationSpec("grid", 1, M, W_M, H_M, T, grid_cells=8)
    uav = np.array([[0.0, 0.0], [W_M, H_M], [2500.0, 2500.0], [1000.0, 4000.0]])
    ue = np.random.default_rng(0).uniform(0, 2500, (500, 2))
    o = encode_observation(spec, np.c_[uav, np.full(4, 200.0)], ue, 499)  # reported (x, y, z)
    assert o.shape == (M, spec.obs_dim) == (4, 2 * 4 + 64 + 1)
    np.testing.assert_allclose(o[:, :2], [[-1, -1], [1, 1], [0, 0], [-0.6, 0.6]], atol=1e-6)
    np.testing.assert_allclose(o[1, 2:4], [-1, -1])  # UAV 1 sees UAV 0 first
    assert o[0, -1] == pytest.approx(1.0)  # last instant: phase 1
    assert np.all(o[:, 4 + 4 + 32 :][:, :-1] >= 0)
    xy = ObservationSpec("xy", 1, M, W_M, H_M, T)
    assert encode_observation(xy, uav, ue, 0).shape == (4, 2)


def test_runtime_never_imports_training() -> None:
    code = (
        "import sys, uavctl.policy, uavctl.planners.dqn; "
        "bad = [m for m in sys.modules if m.startswith('uavctl.train') or m == 'torch']; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_grid_v2_patch_counts_and_v1_still_loads(tmp_path: Path) -> None:
    spec = ObservationSpec(
        "grid", 2, M, W_M, H_M, T, grid_cells=8, patch_cells=3, patch_cell_m=100.0
    )
    assert spec.obs_dim == 2 * M + 64 + 1 + 9
    uav = np.array([[1000.0, 1000.0], [4000.0, 4000.0], [2500.0, 2500.0], [0.0, 0.0]])
    # 4 UEs in UAV 0's centre cell, 2 in the cell to its right (+x), 1 outside every patch
    ue = np.array([[1010.0, 990.0]] * 4 + [[1120.0, 1000.0]] * 2 + [[3000.0, 500.0]])
    o = encode_observation(spec, uav, ue, 0)
    assert o.shape == (M, spec.obs_dim)
    expected = len(ue) * 100.0**2 / (W_M * H_M)
    patch0 = o[0, -9:].reshape(3, 3)  # rows = y, cols = x, from the UAV's lower left
    np.testing.assert_allclose(patch0[1, 1], np.log1p(4 / expected), rtol=1e-6)
    np.testing.assert_allclose(patch0[1, 2], np.log1p(2 / expected), rtol=1e-6)
    assert patch0.sum() == pytest.approx(np.log1p(4 / expected) + np.log1p(2 / expected), rel=1e-6)
    assert np.all(o[1, -9:] == 0)
    # v2's first values are exactly v1's
    v1 = ObservationSpec("grid", 1, M, W_M, H_M, T, grid_cells=8)
    np.testing.assert_array_equal(o[:, : v1.obs_dim], encode_observation(v1, uav, ue, 0))
    # v1 specs keep their old JSON fields (shipped v1 bundles stay byte-compatible)
    assert "patch_cells" not in v1.to_json() and spec.to_json()["patch_cells"] == 3
    assert ObservationSpec.from_json(spec.to_json()) == spec
    path, _ = _make(tmp_path, name="v1")
    assert load_bundle(path).observation.version == 1


# --- the encoder registry (issue 11 §6) ---------------------------------------------------------


def _all_specs() -> list[ObservationSpec]:
    """Every registered encoder; those that score moves bound to the paper's network model."""
    from uavctl.policy.observation import ENCODERS
    from uavctl.scenario import load_scenario

    paper = load_scenario("scenarios/paper.toml")
    return [
        ObservationSpec(name, version, M, W_M, H_M, T).with_scenario_model(paper)
        for name, version in ENCODERS
    ]


def test_every_encoder_stays_within_its_declared_space() -> None:
    """Each registered encoder's values lie within its components' bounds, also in the worst
    case (every UE in one cell, UAVs at the corners), and fit its Gymnasium Box."""
    pytest.importorskip("gymnasium")
    from uavctl.policy.observation import observation_space

    rng = np.random.default_rng(4)
    for spec in _all_specs():
        low, high = spec.bounds()
        box = observation_space(spec)
        assert box.shape == (spec.obs_dim,) == low.shape
        cases = [(rng.uniform(0, W_M, (M, 2)), rng.uniform(0, W_M, (300, 2))) for _ in range(20)]
        corners = np.array([[0.0, 0.0], [W_M, H_M], [0.0, H_M], [W_M, 0.0]])
        cases.append((corners, np.full((300, 2), 10.0)))  # all UEs in one cell at a corner UAV
        for uav, ue in cases:
            for t in (0, T // 2, T - 1):
                if spec.past_instants:  # motion-aware: the UEs of a few instants ago, scattered
                    past = np.clip(ue + rng.normal(0, 2000.0, ue.shape), 0, W_M)
                    o = encode_observation(spec, uav, ue, t, past, spec.past_instants)
                else:
                    o = encode_observation(spec, uav, ue, t)
                assert o.shape == (M, spec.obs_dim)
                assert np.all(o >= low) and np.all(o <= high), (spec, t)
                assert all(box.contains(row) for row in o)


def test_encoder_parameters_are_the_encoders_own() -> None:
    from uavctl.policy import ObservationError

    with pytest.raises(ObservationError, match="no parameter"):
        ObservationSpec("xy", 1, M, W_M, H_M, T, grid_cells=8)  # xy has no grid
    with pytest.raises(ObservationError, match="must be > 0"):
        ObservationSpec("grid", 2, M, W_M, H_M, T, patch_cells=0)
    xy = ObservationSpec("xy", 1, M, W_M, H_M, T)
    assert set(xy.to_json()) == {"encoding", "version", "n_uavs", "width_m", "height_m", "instants"}
    # bundles written before the registry put grid_cells into every spec: still read
    assert ObservationSpec.from_json({**xy.to_json(), "grid_cells": 8}) == xy
    with pytest.raises(ObservationError, match="not a parameter"):
        ObservationSpec.from_json({**xy.to_json(), "zoom": 2})
    with pytest.raises(ObservationError, match="version 9"):
        ObservationSpec("grid", 9, M, W_M, H_M, T)
    for name in ("policies/paper-dqn", "policies/dqn-grid"):  # the shipped bundles still load
        assert load_bundle(name).observation.obs_dim > 0


def test_a_new_encoder_is_one_registered_class(tmp_path: Path) -> None:
    """Registering a class is all it takes: spec, encoding, bounds and a bundle round trip."""
    from dataclasses import dataclass

    from uavctl.policy.observation import ENCODERS, Component, Encoder, register_encoder

    @dataclass(frozen=True)
    class CentreParams:
        scale_m: float = 1000.0

    @register_encoder
    class DistanceToCentre(Encoder):
        name = "test-centre"
        version = 1
        Params = CentreParams
        uses_ues = False

        def components(self, spec: ObservationSpec) -> list[Component]:
            return [Component("distance", 1, 0.0, 10.0)]

        def encode(self, spec, uav_xy_m, ue_xy_m, t):  # type: ignore[no-untyped-def]
            centre = np.array([spec.width_m, spec.height_m]) / 2
            d = np.linalg.norm(uav_xy_m - centre, axis=-1, keepdims=True)
            return d / spec.params.scale_m

    try:
        spec = ObservationSpec("test-centre", 1, M, W_M, H_M, T, scale_m=500.0)
        uav = np.array([[2500.0, 2500.0], [3000.0, 2500.0], [0.0, 0.0], [2500.0, 4500.0]])
        o = encode_observation(spec, uav, np.zeros((0, 2)), 0)
        np.testing.assert_allclose(o[:, 0], [0.0, 1.0, np.hypot(2500, 2500) / 500, 4.0])
        net = NetworkSpec(M, spec.obs_dim, (4,))
        path = save_bundle(tmp_path / "c", net, spec, _random_weights(net), {"step_m": 50.0})
        assert load_bundle(path).observation == spec
    finally:
        del ENCODERS[("test-centre", 1)]


def test_reproduce_retrains_from_the_bundles_record_not_its_path(tmp_path: Path) -> None:
    """A bundle without a `training` record is refused (no guessing a preset from its name)."""
    from uavctl.reproduce import ReproduceConfig, train_bundles

    path, _ = _make(tmp_path, name="dqn-grid-lookalike")
    config = ReproduceConfig(bundles=[str(path)], out_dir=tmp_path / "out", train=True)
    with pytest.raises(BundleError, match="no `training` record"):
        train_bundles(config)


# --- the motion-aware `ego` v2 encoding ---------------------------------------------------------


def test_ego_v2_forecast_patches_show_where_the_crowd_goes() -> None:
    from uavctl.policy import ObservationError, UEHistory

    spec = ObservationSpec("ego", 2, M, W_M, H_M, T, motion_lag_instants=5, forecast_instants=10)
    v1 = ObservationSpec("ego", 1, M, W_M, H_M, T)
    assert spec.past_instants == 5 and spec.obs_dim == v1.obs_dim + 49 + 25
    rng = np.random.default_rng(3)
    uav = rng.uniform(500, 4500, (M, 2))
    ue = rng.uniform(1000, 3000, (400, 2))
    past = ue - np.array([500.0, 0.0])  # every UE moved +x by 100 m per instant over the last 5
    o = encode_observation(spec, uav, ue, 7, past, 5)
    # the first values are v1's; the forecast patches are v1's patches of the UEs 1000 m on
    np.testing.assert_array_equal(o[:, : v1.obs_dim], encode_observation(v1, uav, ue, 7))
    ahead = encode_observation(v1, uav, ue + np.array([1000.0, 0.0]), 7)
    np.testing.assert_allclose(o[:, v1.obs_dim :], ahead[:, 2 * M : 2 * M + 74], rtol=1e-6)
    assert not np.allclose(o[:, v1.obs_dim :], o[:, 2 * M : 2 * M + 74])
    # lag 0 (the first instant): no motion known, the forecast is the snapshot
    still = encode_observation(spec, uav, ue, 0, ue, 0)
    np.testing.assert_array_equal(still[:, v1.obs_dim :], still[:, 2 * M : 2 * M + 74])
    # the forecast stays in the area
    edge = encode_observation(spec, uav, ue, 7, ue - np.array([5000.0, 0.0]), 1)
    assert np.isfinite(edge).all() and edge[:, v1.obs_dim :].sum() > 0
    with pytest.raises(ObservationError, match="5 instants ago"):
        encode_observation(spec, uav, ue, 7)
    with pytest.raises(ObservationError, match="past_lag_instants"):
        encode_observation(spec, uav, ue, 7, past, 6)
    with pytest.raises(ObservationError, match="past UE positions"):
        encode_observation(spec, uav, ue, 7, past[:10], 5)
    # the history the controller keeps gives the env's (t − lag) snapshot
    history = UEHistory(5)
    for t in range(8):
        history.push(t, ue + t)
    snap, lag = history.past(7)
    assert lag == 5 and np.array_equal(snap, ue + 2)
    history.push(7, ue)  # a repeated instant is ignored
    assert np.array_equal(history.past(7)[0], ue + 2)
    history.push(0, ue)  # an earlier instant starts a new run
    assert history.past(0)[1] == 0
    assert history.past(3)[1] == 3  # instants 1, 2 missed: instant 0 is 3 instants back
    with pytest.raises(ObservationError, match="instant 9"):
        history.past(9)  # nothing within 5 instants


def test_ego_v2_planner_sees_what_training_saw(tmp_path: Path) -> None:
    """The dqn planner (positions in, positions out, history kept per run) encodes exactly what
    the training env encoded from the whole trajectory, instant by instant."""
    from uavctl.planners import make_planner, planning_context
    from uavctl.scenario import load_scenario
    from uavctl.train.env import BatchedMovementEnv

    scenario = load_scenario("scenarios/small.toml")
    obs = ObservationSpec.for_scenario("ego", 2, scenario, motion_lag_instants=3)
    net = NetworkSpec(scenario.n_uavs, obs.obs_dim, (16,), 5, "relu")
    start = np.full((scenario.n_uavs, 2), 1000.0)
    meta = {"step_m": scenario.uav_step_m, "initial_uav_xy_m": start.tolist()}
    path = save_bundle(tmp_path / "motion", net, obs, _random_weights(net), meta)
    planner = make_planner(f"dqn:{path}", planning_context(scenario), scenario)
    env = BatchedMovementEnv(scenario, 1, obs, start, instants=8)
    traj = scenario.ue_trajectory(8, 5)
    env_obs = env.set_trajectories(traj[None])
    uav = start.copy()
    for t in range(8):
        np.testing.assert_array_equal(planner.observation(uav, traj[t], t), env_obs[0])
        actions = planner.bundle.act(env_obs[0])
        uav = planner.plan(traj[t], uav, t)
        env_obs, *_ = env.step(actions[None])


def test_ego_v3_planner_sees_what_training_saw_and_the_gains_are_each_moves(
    tmp_path: Path,
) -> None:
    """`ego` v3 = `ego` v2 + each move's gain: the planner (network model bound from the
    scenario flown) encodes what the training env encoded, and the gains are the rate-change
    of that move alone, scored afresh."""
    from uavctl.netmodel.mobility import MOVES
    from uavctl.netmodel.network import sum_rate
    from uavctl.netmodel.reward import rate_change_reward
    from uavctl.planners import make_planner, planning_context
    from uavctl.policy.observation import ObservationError, encode_batch
    from uavctl.scenario import load_scenario
    from uavctl.train.env import BatchedMovementEnv

    scenario = load_scenario("scenarios/small.toml")
    obs = ObservationSpec.for_scenario("ego", 3, scenario, motion_lag_instants=3)
    assert obs.network is not None and obs.step_m == scenario.uav_step_m
    v2 = ObservationSpec.for_scenario("ego", 2, scenario, motion_lag_instants=3)
    assert obs.obs_dim == v2.obs_dim + 5
    net = NetworkSpec(scenario.n_uavs, obs.obs_dim, (16,), 5, "relu")
    start = np.full((scenario.n_uavs, 2), 1000.0)
    start[0] = [0.0, 500.0]  # on the edge: its "left" move is clamped, a stay (gain 0)
    meta = {"step_m": scenario.uav_step_m, "initial_uav_xy_m": start.tolist()}
    path = save_bundle(tmp_path / "gain", net, obs, _random_weights(net), meta)
    saved = load_bundle(path)
    assert saved.observation.network is None  # the model is bound at run time, never saved
    planner = make_planner(f"dqn:{path}", planning_context(scenario), scenario)
    env = BatchedMovementEnv(scenario, 1, obs, start, instants=6)
    traj = scenario.ue_trajectory(6, 5)
    env_obs = env.set_trajectories(traj[None])
    uav = start.copy()
    network = scenario.network()
    for t in range(6):
        mine = planner.observation(uav, traj[t], t)
        np.testing.assert_array_equal(mine, env_obs[0])
        if t == 0:
            assert mine[0, v2.obs_dim] == 0.0  # "left" from x = 0 is clamped: a stay
        for j in range(scenario.n_uavs):
            stay = sum_rate(network, traj[t], uav)
            for a, move in enumerate(MOVES):
                moved = uav.copy()
                moved[j] = np.clip(uav[j] + move * scenario.uav_step_m, 0.0, scenario.width_m)
                want = rate_change_reward(stay, sum_rate(network, traj[t], moved)) / 10.0
                assert mine[j, v2.obs_dim + a] == pytest.approx(float(want), abs=1e-9)
        actions = planner.bundle.act(env_obs[0])
        uav = planner.plan(traj[t], uav, t)
        env_obs, *_ = env.step(actions[None])
    with pytest.raises(ObservationError, match="network model"):
        encode_batch(saved.observation, start[None], traj[:1], np.array([0]),
                     traj[:1], np.array([0]))  # fmt: skip


def test_ego_v4_probes_are_each_long_move_and_a_v3_bundle_starts_it_unchanged(
    tmp_path: Path,
) -> None:
    """`ego` v4 = `ego` v3 + long probes: its first values are v3's to the bit, each probe is
    the sum-rate change of that long move alone (clamped to the area), scored afresh, now and
    on the forecast; a v3 bundle's weights widened with zeros act the same on it."""
    from uavctl.netmodel.mobility import MOVES
    from uavctl.netmodel.network import sum_rate
    from uavctl.policy.observation import (
        PROBE_GAIN_FULL_SCALE_PCT,
        ObservationError,
        encode_batch,
        forecast_ue_xy_m,
    )
    from uavctl.scenario import load_scenario
    from uavctl.train.td import observation_extension

    scenario = load_scenario("scenarios/small.toml")
    v3 = ObservationSpec.for_scenario("ego", 3, scenario, motion_lag_instants=3)
    v4 = ObservationSpec.for_scenario(
        "ego",
        4,
        scenario,
        motion_lag_instants=3,
        probe_near_steps=2,
        probe_far_steps=6,
        probe_forecast_instants=25.0,
    )
    assert observation_extension(v3, v4) == 12
    traj = scenario.ue_trajectory(8, 3)
    uav = np.array([[0.0, 500.0], [1200.0, 900.0]])[: scenario.n_uavs]
    args = (uav[None], traj[7:8], np.array([7]), traj[4:5], np.array([3]))
    now4, now3 = encode_batch(v4, *args)[0], encode_batch(v3, *args)[0]
    np.testing.assert_array_equal(now4[:, : v3.obs_dim], now3)
    network, step = scenario.network(), scenario.uav_step_m
    ahead = forecast_ue_xy_m(v4, traj[7:8], traj[4:5], np.array([3]), 25.0)[0]
    directions = [d for d in MOVES if d.any()]
    for j in range(len(uav)):
        probes = [(traj[7], 2), (traj[7], 6), (ahead, 6)]
        k = v3.obs_dim
        for ues, steps in probes:
            stay = sum_rate(network, ues, uav)
            for d in directions:
                moved = uav.copy()
                moved[j] = np.clip(uav[j] + d * steps * step, 0.0, scenario.width_m)
                change_pct = 100.0 * (sum_rate(network, ues, moved) - stay) / stay
                want = np.clip(change_pct / PROBE_GAIN_FULL_SCALE_PCT, -1.0, 1.0)
                assert now4[j, k] == pytest.approx(float(want), abs=1e-9), (j, k)
                k += 1
    assert now4[0, v3.obs_dim] == 0.0  # "left" from x = 0 is clamped: no change
    # a v3 bundle widened with zero weights on the probes acts as it did
    net3 = NetworkSpec(scenario.n_uavs, v3.obs_dim, (16,), 5, "relu")
    w3 = _random_weights(net3)
    (w0, b0), rest = w3[0], w3[1:]
    pad = np.zeros((w0.shape[0], 12, w0.shape[2]), dtype=w0.dtype)
    net4 = NetworkSpec(scenario.n_uavs, v4.obs_dim, (16,), 5, "relu")
    meta = {"step_m": step}
    b3 = load_bundle(save_bundle(tmp_path / "v3", net3, v3, w3, meta))
    b4 = load_bundle(
        save_bundle(tmp_path / "v4", net4, v4, [(np.concatenate([w0, pad], 1), b0), *rest], meta)
    )
    # (float32 sums over 12 more zero terms: equal to rounding)
    np.testing.assert_allclose(b4.q_values(now4), b3.q_values(now3), rtol=0, atol=1e-5)
    np.testing.assert_array_equal(b4.act(now4), b3.act(now3))
    with pytest.raises(ObservationError, match="probe_near_steps = 7, probe_far_steps = 6"):
        ObservationSpec.for_scenario("ego", 4, scenario, probe_near_steps=7, probe_far_steps=6)
    with pytest.raises(ObservationError, match="probe_near_steps = 6, probe_far_steps = 6"):
        ObservationSpec.for_scenario("ego", 4, scenario, probe_near_steps=6, probe_far_steps=6)


def test_dqn_ensemble_takes_the_mean_q_of_its_members() -> None:
    from uavctl.planners import make_planner, planning_context
    from uavctl.policy import BundleError
    from uavctl.scenario import load_scenario
    from uavctl.train.reference import initial_positions

    scenario = load_scenario("scenarios/paper.toml")
    context = planning_context(scenario)
    members = ["policies/dqn-motion", "policies/dqn-motion-seed2", "policies/dqn-motion-seed3"]
    ensemble = make_planner("dqn-ensemble:" + ",".join(members), context, scenario)
    singles = [make_planner(f"dqn:{m}", context, scenario) for m in members]
    same = make_planner("dqn-ensemble:policies/dqn-motion,policies/dqn-motion", context, scenario)
    traj = scenario.ue_trajectory(12, 7)
    uav = initial_positions(scenario)
    ensemble.reset(uav)
    same.reset(uav)
    differs = 0
    for t in range(12):
        obs = singles[0].observation(uav, traj[t], t)
        q = [s.bundle.q_values(obs) for s in singles]
        expected = singles[0].apply_actions(uav, np.argmax(np.mean(q, axis=0), axis=-1))
        # one bundle twice is that bundle
        np.testing.assert_array_equal(
            same.plan(traj[t], uav, t), uav + singles[0].bundle.moves[np.argmax(q[0], axis=-1)] * 50
        )
        planned = ensemble.plan(traj[t], uav, t)
        np.testing.assert_array_equal(planned, expected)
        differs += int(np.any(np.argmax(q[0], -1) != np.argmax(np.mean(q, axis=0), -1)))
        uav = planned
    assert differs > 0  # the mean overrules the first member somewhere: not a copy of it
    assert ensemble.chosen_actions() is not None
    with pytest.raises(BundleError, match="field observation"):
        make_planner("dqn-ensemble:policies/dqn-motion,policies/dqn-crowd", context, scenario)
    with pytest.raises(BundleError, match="at least two"):
        make_planner("dqn-ensemble:policies/dqn-motion", context, scenario)


def _edit_doc(path: Path, edit: Callable[[dict], object]) -> None:
    doc = json.loads((path / "policy.json").read_text())
    edit(doc)
    (path / "policy.json").write_text(json.dumps(doc))


BAD_FIELDS = {
    "step-nan": (lambda d: d.update(step_m=float("nan")), r"field step_m = nan"),
    "step-zero": (lambda d: d.update(step_m=0), r"field step_m = 0"),
    "action-without-dx": (lambda d: d["actions"][0].pop("dx"), r"field actions\[0\]"),
    "action-as-text": (lambda d: d["actions"].__setitem__(2, "up"), r"field actions\[2\]"),
    "action-100-steps": (lambda d: d["actions"][1].update(dx=100.0), r"field actions\[1\]"),
    "actions-swapped": (
        lambda d: d["actions"].__setitem__(slice(0, 2), d["actions"][1::-1]),
        r"field actions\[0\]",
    ),
    "obs-dim-fraction": (
        lambda d: d["network"].update(obs_dim=d["network"]["obs_dim"] + 0.7),
        r"field network\.obs_dim = .* must be an integer",
    ),
    "start-outside-area": (
        lambda d: d.update(initial_uav_xy_m=[[0.0, 0.0]] * (M - 1) + [[W_M + 10.0, 0.0]]),
        r"field initial_uav_xy_m = .* inside the",
    ),
    "start-wrong-count": (
        lambda d: d.update(initial_uav_xy_m=[[10.0, 10.0]]),
        r"field initial_uav_xy_m",
    ),
}


@pytest.mark.parametrize("case", BAD_FIELDS, ids=list(BAD_FIELDS))
def test_rejects_moves_step_and_start_that_would_fly_wrong(tmp_path: Path, case: str) -> None:
    """Fields a planner flies by (the move table, the step, the start) are checked on load:
    before, a NaN step ran to a NaN result and an edited move table was flown silently."""
    path, _ = _make(tmp_path)
    edit, message = BAD_FIELDS[case]
    _edit_doc(path, edit)
    with pytest.raises(BundleError, match=message):
        load_bundle(path)


@pytest.mark.parametrize("bad", ["nan", "int"])
def test_rejects_weights_that_are_not_finite_floats(tmp_path: Path, bad: str) -> None:
    import hashlib

    from safetensors.numpy import load_file, save_file

    path, _ = _make(tmp_path)
    wfile = path / "weights.safetensors"
    tensors = load_file(str(wfile))
    name = sorted(tensors)[0]
    if bad == "nan":
        tensors[name] = tensors[name].copy()
        tensors[name].flat[0] = np.nan
    else:
        tensors[name] = tensors[name].astype(np.int32)
    save_file(tensors, str(wfile))
    _edit_doc(
        path, lambda d: d["weights"].update(sha256=hashlib.sha256(wfile.read_bytes()).hexdigest())
    )
    with pytest.raises(BundleError, match=rf"tensor {re.escape(name)} (holds NaN|has dtype int32)"):
        load_bundle(path)
