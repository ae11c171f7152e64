"""The compiled fast paths (random walk, association/SINR) give the numpy reference's bits.

Each fast path keeps its array-code reference beside it (`RandomWalkMobility.
trajectory_reference`, `links.association_sinr_reference`); these tests pin that the two agree
bit for bit, down to a whole seeded training run's weights, replay and scalars.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest

import uavctl.netmodel.links as links
import uavctl.netmodel.mobility as mobility
from uavctl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))

needs_numba = pytest.mark.skipif(
    mobility._walk_kernel is None or links._association_kernel is None,
    reason="numba not installed: only the reference paths run",
)


@needs_numba
@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_walk_kernel_is_the_reference_walk(path: Path) -> None:
    sc = load_scenario(path)
    mob = sc.mobility(sc.instants)
    for seed in (2, 91, 4_000_017):
        fast_rng = np.random.default_rng([seed, 0x3A1C])
        ref_rng = np.random.default_rng([seed, 0x3A1C])
        fast = mob.trajectory(sc.seeds.ue_init, fast_rng)
        ref = mob.trajectory_reference(sc.seeds.ue_init, ref_rng)
        assert fast.shape == ref.shape == (sc.instants, sc.n_ues, 2)
        assert fast.tobytes() == ref.tobytes(), f"{path.stem} walk {seed}"
        # the same draws were taken: the generator continues identically
        assert fast_rng.bit_generator.state == ref_rng.bit_generator.state
        assert fast_rng.random() == ref_rng.random()


@needs_numba
def test_walk_kernel_short_horizons_and_one_instant() -> None:
    sc = load_scenario(ROOT / "scenarios/paper.toml")
    for n_t in (1, 2, 7):
        mob = sc.mobility(n_t)
        a = mob.trajectory(1, np.random.default_rng(5))
        b = mob.trajectory_reference(1, np.random.default_rng(5))
        assert a.tobytes() == b.tobytes()


def _both(radio, dist, rx, ok, gdist, grx):  # type: ignore[no-untyped-def]
    fast = links.association_sinr(radio, dist, rx, ok, gdist, grx)
    ref = links.association_sinr_reference(radio, dist, rx, ok, gdist, grx)
    return fast, ref


def _assert_same(fast, ref) -> None:  # type: ignore[no-untyped-def]
    for a, b in zip(fast, ref, strict=True):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert a.tobytes() == b.tobytes()


@needs_numba
@pytest.mark.parametrize("spectrum", ["shared", "split"])
@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_association_kernel_is_the_reference(path: Path, spectrum: str) -> None:
    sc = load_scenario(path)
    net = sc.network()
    radio = dataclasses.replace(net.radio, spectrum=spectrum)
    net = dataclasses.replace(net, radio=radio)
    rng = np.random.default_rng(7)
    traj = sc.ue_trajectory(40)
    for n_env in (1, 8):
        ue = traj[rng.integers(0, 40, n_env)]
        uav = rng.uniform(0.0, [sc.width_m, sc.height_m], (n_env, sc.n_uavs, 2))
        lt = links.LinkTables.build(net, ue, uav)
        tables = (lt.uav_dist_m, lt.uav_rx_mw, lt.uav_eligible, lt.gbs_dist_m, lt.gbs_rx_mw)
        _assert_same(*_both(radio, *tables))
        # no GBS and UEs out of every UAV's reach: serving −1, SINR 0
        ok = lt.uav_eligible & (rng.random(lt.uav_eligible.shape) < 0.3)
        fast, ref = _both(radio, lt.uav_dist_m, lt.uav_rx_mw, ok, lt.gbs_dist_m[..., :0],
                          lt.gbs_rx_mw[..., :0])  # fmt: skip
        assert (ref[0] == -1).any()
        _assert_same(fast, ref)
        # one shared (U, G) ground table for the whole batch, and the sum-rate path
        shared_ground = (lt.gbs_dist_m[0], lt.gbs_rx_mw[0])
        _assert_same(*_both(radio, *tables[:3], *shared_ground))


@needs_numba
def test_association_kernel_ties_and_many_base_stations() -> None:
    """Equal distances go to the GBS, then the lower UAV; > 8 stations sum pairwise."""
    sc = load_scenario(ROOT / "scenarios/paper.toml")
    rng = np.random.default_rng(3)
    for spectrum in ("shared", "split"):
        radio = dataclasses.replace(sc.network().radio, spectrum=spectrum)
        for n_uav, n_gbs in ((4, 1), (12, 3), (0, 2), (3, 0), (40, 9)):
            shape = (2, 300)
            dist = rng.choice([100.0, 200.0, 300.0], (*shape, n_uav))  # many ties
            rx = 10.0 ** rng.uniform(-12, -6, (*shape, n_uav))
            ok = rng.random((*shape, n_uav)) < 0.8
            gdist = rng.choice([100.0, 200.0, 300.0], (*shape, n_gbs))
            grx = 10.0 ** rng.uniform(-12, -6, (*shape, n_gbs))
            _assert_same(*_both(radio, dist, rx, ok, gdist, grx))


def _run(tmp_path: Path, name: str):  # type: ignore[no-untyped-def]
    import torch

    from uavctl.train.dqn import make_args, train

    args = make_args(
        "paper", seed=3, episodes=8, n_envs=4, instants=40, eval_every_episodes=4,
        progress=False, out_dir=str(tmp_path), run_name=name, checkpoint_every_episodes=0,
    )  # fmt: skip
    result = train(args)
    ckpt = torch.load(result.checkpoint, map_location="cpu", weights_only=False)
    with (result.run_dir / "scalars.csv").open() as f:
        scalars = [
            (r["name"], r["episode"], r["global_step"], r["value"])
            for r in csv.DictReader(f)
            if not r["name"].endswith("_per_s")  # a timing
        ]
    return ckpt, scalars, result.final_eval_sum_rate_bps


def _tensors(state, prefix: str = ""):  # type: ignore[no-untyped-def]
    import torch

    if isinstance(state, torch.Tensor):
        yield prefix, state
    elif isinstance(state, dict):
        for k, v in state.items():
            yield from _tensors(v, f"{prefix}.{k}")
    elif isinstance(state, list | tuple):
        for i, v in enumerate(state):
            yield from _tensors(v, f"{prefix}[{i}]")


@needs_numba
@pytest.mark.slow
def test_training_run_is_bit_identical_to_the_reference_paths(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Same seed: the fast paths and the numpy references give the same trained weights, target
    net, Adam state, replay contents and every logged scalar, bit for bit."""
    fast = _run(tmp_path, "fast")
    monkeypatch.setattr(mobility, "FAST_WALK", False)
    monkeypatch.setattr(links, "FAST_LINKS", False)
    ref = _run(tmp_path, "reference")
    assert fast[1] == ref[1] and len(fast[1]) > 10
    assert fast[2] == ref[2]
    for key in ("q_net", "target_net", "optimizer", "replay"):
        a, b = dict(_tensors(fast[0][key])), dict(_tensors(ref[0][key]))
        assert a.keys() == b.keys() and a
        for name in a:
            assert a[name].dtype == b[name].dtype and a[name].shape == b[name].shape
            assert a[name].numpy().tobytes() == b[name].numpy().tobytes(), f"{key}{name}"


@needs_numba
def test_row_wise_moves_and_rates_match_fresh_tables() -> None:
    """Moves on some rows only, stays, a caller that moves its own array first, and set_ues:
    the incrementally kept tables and sum rates equal tables built afresh, bit for bit."""
    sc = load_scenario(ROOT / "scenarios/paper.toml")
    net = sc.network()
    rng = np.random.default_rng(11)
    traj = sc.ue_trajectory(30)
    n_env = 6
    ue = traj[rng.integers(0, 30, n_env)]
    uav = rng.uniform(0.0, 5000.0, (n_env, sc.n_uavs, 2))
    lt = links.LinkTables.build(net, ue, uav)  # shares `uav` until its first move
    lt.sum_rate_bps()
    for step in range(40):
        j = step % sc.n_uavs
        moved = rng.random(n_env) < [0.0, 0.3, 1.0, 0.5][step % 4]
        new = uav[:, j] + moved[:, None] * rng.choice([-50.0, 50.0], (n_env, 2))
        uav[:, j] = new  # the env writes its positions before telling the tables
        lt.move_uav(j, new)
        if step == 25:
            ue = traj[rng.integers(0, 30, n_env)]
            lt.set_ues(ue)
        fresh = links.LinkTables.build(net, ue, uav.copy())
        for name in ("uav_dist_m", "uav_rx_mw", "uav_eligible"):
            assert getattr(lt, name).tobytes() == getattr(fresh, name).tobytes(), (step, name)
        assert lt.sum_rate_bps().tobytes() == fresh.sum_rate_bps().tobytes(), step
        ref = links.association_sinr_reference(
            net.radio, fresh.uav_dist_m, fresh.uav_rx_mw, fresh.uav_eligible,
            fresh.gbs_dist_m, fresh.gbs_rx_mw,
        )  # fmt: skip
        ref_rate = net.radio.bandwidth_hz * np.sum(np.log2(1.0 + ref[1]), axis=-1)
        assert lt.sum_rate_bps().tobytes() == ref_rate.tobytes(), step


@needs_numba
@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_uav_links_kernels_are_the_reference(path: Path) -> None:
    """Distances, mean received powers and eligibility, own heights, a UE right below a UAV,
    positions off the area, whole tables and single moved columns."""
    sc = load_scenario(path)
    radio = sc.network().radio
    rng = np.random.default_rng(5)
    traj = sc.ue_trajectory(20)
    for n_env, n_uav in ((1, sc.n_uavs), (8, sc.n_uavs), (8, 1), (3, 1)):
        ue = traj[rng.integers(0, 20, n_env)]
        xy = rng.uniform(-100.0, [sc.width_m + 100.0, sc.height_m + 100.0], (n_env, n_uav, 2))
        xy[0, 0] = ue[0, 0]  # horizontal distance 0
        height = rng.uniform(50.0, 400.0, (n_env, n_uav))
        fast = links.uav_links(radio, ue, xy, height, links.NUMPY)
        ref = links.uav_links_reference(radio, ue, xy, height, links.NUMPY)
        _assert_same(fast, ref)
        # one unbatched configuration (a CandidateScorer's tables) takes the kernels on B = 1
        fast = links.uav_links(radio, ue[0], xy[0], height[0], links.NUMPY)
        ref = links.uav_links_reference(radio, ue[0], xy[0], height[0], links.NUMPY)
        _assert_same(fast, ref)


@needs_numba
def test_patch_count_kernel_is_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """The egocentric UE-count patches (every `ego` encoding) from the compiled counter equal
    the array code's, cell for cell, with UEs exactly on cell edges and outside the patch."""
    import uavctl.policy.observation as observation

    rng = np.random.default_rng(11)
    uav = rng.uniform(0, 5000, (3, 4, 2))
    ue = rng.uniform(-100, 5100, (3, 700, 2))
    ue[:, :50] = np.round(ue[:, :50] / 250.0) * 250.0  # on the lattice of the cells' edges
    uav[:, 0] = [2500.0, 2500.0]
    for p, c in ((7, 250.0), (5, 1000.0), (3, 50.0)):
        fast = observation._ue_patch_counts(p, c, uav, ue)
        monkeypatch.setattr(observation, "FAST_PATCHES", False)
        ref = observation._ue_patch_counts(p, c, uav, ue)
        monkeypatch.setattr(observation, "FAST_PATCHES", True)
        assert fast.shape == ref.shape == (3, 4, p * p)
        np.testing.assert_array_equal(fast, ref)
        assert fast.sum() > 0
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    spec = observation.ObservationSpec.for_scenario("ego", 2, sc)
    walk = sc.ue_trajectory(8, 1)
    uavs = rng.uniform(0, 5000, (8, sc.n_uavs, 2))
    history_fast = observation.UEHistory(spec.past_instants)
    history_ref = observation.UEHistory(spec.past_instants)
    for t in range(8):
        fast = history_fast.encode(spec, uavs[t], walk[t], t)
        monkeypatch.setattr(observation, "FAST_PATCHES", False)
        ref = history_ref.encode(spec, uavs[t], walk[t], t)
        monkeypatch.setattr(observation, "FAST_PATCHES", True)
        np.testing.assert_array_equal(fast, ref)
