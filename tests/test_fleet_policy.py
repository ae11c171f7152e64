"""The fleet-agnostic policy: `ego-set` encoder, deep-set network, bundles with trained ranges."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from uavctl.policy import BundleError, ObservationSpec, encode_observation, load_bundle
from uavctl.policy.bundle import save_bundle
from uavctl.policy.deepset import DeepSetSpec, init_weights, torch_module
from uavctl.policy.observation import SLOT_FEATURES, ego_set_layout

RANGES = {"n_uavs": [2, 64], "n_ues": [200, 20000], "area_side_m": [2000.0, 16000.0]}


def _spec(n_uavs: int, width: float, gbs: np.ndarray, **params) -> ObservationSpec:
    return ObservationSpec("ego-set", 1, n_uavs, width, width, 200, gbs_xy_m=gbs, **params)


def _world(n_uavs: int, n_ues: int, width: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    uav = rng.uniform(0, width, (n_uavs, 2))
    # a crowd and a uniform rest, so that the patches differ between UAVs
    ue = np.concatenate(
        [rng.normal(width / 3, width / 20, (n_ues // 2, 2)), rng.uniform(0, width, (n_ues // 2, 2))]
    ).clip(0, width)
    gbs = rng.uniform(0, width, (3, 2))
    return uav, ue, gbs


def _bundle(tmp_path, net: DeepSetSpec, obs: ObservationSpec, weights, ranges=RANGES):
    meta = {
        "preset": "dqn-fleet",
        "step_m": 50.0,
        "trained_ranges": ranges,
        "scenario": {"name": "paper", "content_hash": "0" * 64, "path": "scenarios/paper.toml"},
    }
    return save_bundle(tmp_path / "fleet", net, obs, weights, meta)


def test_density_patches_match_a_direct_count() -> None:
    """The summed-area patches equal counting every UE into the UAV's cells (UAVs on the base
    grid, so no snapping), as log(1 + share per km² / ref)."""
    uav, ue, gbs = _world(7, 3000, 6000.0)
    uav = np.round(uav / 50.0) * 50.0
    spec = _spec(7, 6000.0, gbs)
    obs = encode_observation(spec, uav, ue, 10)
    p = spec.params
    for k, cell in enumerate((p.fine_cell_m, p.mid_cell_m, p.coarse_cell_m)):
        s = p.patch_cells
        idx = np.floor((ue[None] - uav[:, None]) / cell + s / 2).astype(int)
        inside = np.all((idx >= 0) & (idx < s), axis=-1)
        counts = np.zeros((7, s * s))
        for j in range(7):
            np.add.at(counts[j], idx[j][inside[j]][:, 1] * s + idx[j][inside[j]][:, 0], 1)
        expect = np.log1p(counts / len(ue) / (cell * cell / 1e6) / p.density_ref_share_per_km2)
        np.testing.assert_allclose(obs[:, k * s * s : (k + 1) * s * s], expect, rtol=1e-5)


def test_slots_hold_the_nearest_neighbours_and_gbs_in_km() -> None:
    uav = np.array([[1000.0, 1000.0], [1300.0, 1400.0], [5000.0, 1000.0]])
    gbs = np.array([[1000.0, 2000.0], [9000.0, 9000.0]])
    spec = _spec(3, 10000.0, gbs)
    own, k, g = ego_set_layout(spec.params)
    row = encode_observation(spec, uav, np.zeros((0, 2)), 0)[0]
    slots = row[own : own + k * SLOT_FEATURES].reshape(k, SLOT_FEATURES)
    np.testing.assert_allclose(slots[0], [0.3, 0.4, 0.5, 1.0], rtol=1e-6)
    np.testing.assert_allclose(slots[1], [4.0, 0.0, 4.0, 1.0], rtol=1e-6)
    assert not slots[2:].any()  # padded and masked: only two other UAVs
    gslots = row[own + k * SLOT_FEATURES :].reshape(g, SLOT_FEATURES)
    np.testing.assert_allclose(gslots[0], [0.0, 1.0, 1.0, 1.0], rtol=1e-6)
    assert gslots[1, 3] == 1.0 and not gslots[2:].any()


def test_q_values_ignore_the_order_of_neighbours() -> None:
    """Deep-set invariance: shuffling the slots of one observation leaves Q unchanged (numpy
    and torch), and renumbering the fleet only renumbers the rows."""
    import torch

    uav, ue, gbs = _world(12, 2000, 5000.0, seed=4)
    spec = _spec(12, 5000.0, gbs)
    net = DeepSetSpec.for_observation(spec)
    weights = init_weights(net, seed=1)
    obs = encode_observation(spec, uav, ue, 3)
    q = net.forward_numpy(weights, obs)
    own, k, g = ego_set_layout(spec.params)
    rng = np.random.default_rng(0)
    shuffled = obs.copy()
    for row in shuffled:
        slots = row[own : own + k * SLOT_FEATURES].reshape(k, SLOT_FEATURES)
        row[own : own + k * SLOT_FEATURES] = slots[rng.permutation(k)].ravel()
        gs = row[own + k * SLOT_FEATURES :].reshape(g, SLOT_FEATURES)
        row[own + k * SLOT_FEATURES :] = gs[rng.permutation(g)].ravel()
    assert not np.array_equal(shuffled, obs)
    np.testing.assert_allclose(net.forward_numpy(weights, shuffled), q, rtol=1e-5, atol=1e-6)
    module = torch_module(net, weights)
    with torch.no_grad():
        tq = module(torch.as_tensor(shuffled)).numpy()
    np.testing.assert_allclose(tq, q, rtol=1e-4, atol=1e-5)
    perm = rng.permutation(12)
    q_perm = net.forward_numpy(weights, encode_observation(spec, uav[perm], ue, 3))
    np.testing.assert_allclose(q_perm, q[perm], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("n_uavs", [2, 3, 5, 16, 33, 64])
def test_any_fleet_size_flies_with_one_network(tmp_path, n_uavs: int) -> None:
    """One bundle, any fleet 2..64: on scenarios of that size the planner applies to every UAV
    the network's greedy action for it, one 50 m step of the MOVES table or stay. The untrained
    network mostly picks stay (for 2 UAVs only stay), so no UAV is required to move."""
    from uavctl.netmodel.mobility import MOVES
    from uavctl.planners import PolicyPlanner, make_planner, planning_context
    from uavctl.scenario import parse_scenario
    from uavctl.train.dqn import make_args
    from uavctl.train.fleet import random_fleet_tree

    args = make_args("dqn-fleet")
    tree = random_fleet_tree(args, 7)
    width = 8000.0
    rng = np.random.default_rng(n_uavs)
    tree["area"] = {"width_m": width, "height_m": width}
    tree["uavs"]["count"] = n_uavs
    tree["uavs"]["launch_xy_m"] = rng.uniform(100, width - 100, (n_uavs, 2)).round().tolist()
    tree["gbs"] = [{"x_m": 4000.0, "y_m": 4000.0, "tx_dbm": 40.0}]
    tree = {**tree, "ues": {**tree["ues"], "count": 1000}}
    scenario = parse_scenario(tree, source="test")
    spec = ObservationSpec.for_scenario("ego-set", 1, scenario)
    net = DeepSetSpec.for_observation(spec)
    path = _bundle(tmp_path, net, spec, init_weights(net, seed=2))
    planner = make_planner(f"dqn:{path}", planning_context(scenario), scenario)
    assert isinstance(planner, PolicyPlanner)
    walk = scenario.ue_trajectory(3, 1)
    uav = scenario.launch_xy_m
    assert scenario.uav_step_m == 50.0
    for t in range(3):
        new = planner.plan(walk[t], uav, t)
        assert new.shape == (n_uavs, 2)
        actions = planner.chosen_actions()
        assert actions is not None and actions.shape == (n_uavs,)
        # each UAV's greedy action of the network on its own row (a repeated instant leaves the
        # planner's UE history as it was) ...
        obs = planner.observation(uav, walk[t], t)
        np.testing.assert_array_equal(planner.policy_bundle().act(obs), actions)
        # ... is the move it made: that step of the table, clamped to the area
        expected = np.clip(uav + MOVES[actions] * 50.0, 0.0, width)
        np.testing.assert_array_equal(new, expected)
        uav = new


def test_outside_the_trained_ranges_is_refused_naming_field_and_value(tmp_path) -> None:
    _, _, gbs = _world(4, 500, 5000.0)
    spec = _spec(4, 5000.0, gbs)
    net = DeepSetSpec.for_observation(spec)
    path = _bundle(tmp_path, net, spec, init_weights(net, 0))
    load_bundle(path, n_uavs=64, n_ues=20000, area_m=(16000.0, 2000.0))  # the edges are in
    with pytest.raises(BundleError, match=r"trained_ranges\.n_uavs = \[2, 64\].* 80 UAVs"):
        load_bundle(path, n_uavs=80)
    with pytest.raises(BundleError, match=r"trained_ranges\.n_uavs = \[2, 64\].* 1 UAVs"):
        load_bundle(path, n_uavs=1)
    with pytest.raises(BundleError, match=r"trained_ranges\.n_ues = \[200, 20000\].* 30000 UEs"):
        load_bundle(path, n_uavs=4, n_ues=30000)
    with pytest.raises(BundleError, match=r"trained_ranges\.area_side_m = .* 20000 m area side"):
        load_bundle(path, n_uavs=4, area_m=(5000.0, 20000.0))
    # a bundle without its ranges is refused when loaded, naming the field
    with pytest.raises(BundleError, match=r"trained_ranges"):
        _bundle(tmp_path / "bad", net, spec, init_weights(net, 0), ranges={"n_uavs": [2, 4]})


def test_fleet_specific_bundles_keep_the_fleet_size_check() -> None:
    with pytest.raises(BundleError, match=r"field n_uavs = 4.* 16 UAVs"):
        load_bundle("paper-dqn", n_uavs=16)


def test_bundle_round_trip_is_the_trained_torch_module(tmp_path) -> None:
    """A real torch module → bundle file → numpy forward and the torch path agree with it."""
    import torch

    uav, ue, gbs = _world(9, 1500, 7000.0, seed=3)
    spec = _spec(9, 7000.0, gbs)
    net = DeepSetSpec.for_observation(spec, head_hidden=(32, 16))
    torch.manual_seed(5)
    module = torch_module(net)
    path = _bundle(tmp_path, net, spec, module.numpy_weights())
    bundle = load_bundle(path, n_uavs=9, n_ues=1500, area_m=(7000.0, 7000.0))
    assert bundle.fleet_agnostic and bundle.network == net
    assert bundle.trained_ranges == RANGES
    obs = encode_observation(bundle.observation, uav, ue, 5)
    with torch.no_grad():
        expect = module(torch.as_tensor(obs)).numpy()
    np.testing.assert_allclose(bundle.q_values(obs), expect, rtol=1e-5, atol=1e-6)
    torch_path = bundle.torch_policy("cpu")
    np.testing.assert_allclose(torch_path.q_values(obs), expect, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(torch_path.act(obs), bundle.act(obs))
    # a tensor of the wrong shape is refused naming it
    from safetensors.numpy import load_file, save_file

    tensors = load_file(str(path / "weights.safetensors"))
    tensors["head.0.weight"] = tensors["head.0.weight"][:-1]
    save_file(tensors, str(path / "weights.safetensors"))
    doc = (path / "policy.json").read_text()

    d = json.loads(doc)
    weights = (path / "weights.safetensors").read_bytes()
    d["weights"]["sha256"] = hashlib.sha256(weights).hexdigest()  # recorded for the bad file
    (path / "policy.json").write_text(json.dumps(d))
    with pytest.raises(BundleError, match=r"tensor head\.0\.weight has shape"):
        load_bundle(path)


def test_fleet_training_exports_a_bundle_with_its_ranges(tmp_path) -> None:
    """The random-fleet trainer runs end to end on tiny fleets; the export records its ranges
    and the loaded bundle refuses a fleet beyond them."""
    from uavctl.train.dqn import make_args, train
    from uavctl.train.export import export_checkpoint

    args = make_args(
        "dqn-fleet",
        fleet_max_uavs=4,
        fleet_max_ues=400,
        fleet_max_area_m=4000.0,
        fleet_instants=20,
        fleet_window_instants=5,
        episodes=12,
        learning_starts=20,
        batch_size=16,
        hidden_sizes=(16,),
        set_hidden=8,
        eval_every_episodes=6,
        validation_seeds=(101,),
        max_wall_s=0.0,
        out_dir=str(tmp_path),
        run_name="r",
        progress=False,
    )
    result = train(args)
    assert result.episodes >= 12 and result.agent_steps > 0
    out = export_checkpoint(result.checkpoint, tmp_path / "b")
    bundle = load_bundle(out)
    assert bundle.trained_ranges == {
        "n_uavs": [2, 4],
        "n_ues": [200, 400],
        "area_side_m": [2000.0, 4000.0],
    }
    assert bundle.metadata["training_progress"]["complete"] is True
    with pytest.raises(BundleError, match=r"trained_ranges\.n_uavs = \[2, 4\].* 5 UAVs"):
        load_bundle(out, n_uavs=5)


def test_spec_round_trips_and_binds_to_another_scenario() -> None:
    from uavctl.scenario import load_scenario

    _, _, gbs = _world(4, 10, 5000.0)
    spec = _spec(4, 5000.0, gbs, n_neighbours=3)
    back = ObservationSpec.from_json(spec.to_json())
    assert back == spec and back.gbs_xy_m == spec.gbs_xy_m
    large = load_scenario("large")
    bound = spec.bind(large)
    assert bound.params == spec.params and bound.obs_dim == spec.obs_dim
    assert (bound.n_uavs, bound.width_m) == (16, 8000.0)
    np.testing.assert_array_equal(np.array(bound.gbs_xy_m), large.gbs_xy_m)
