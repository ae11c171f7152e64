"""Invariants of the SINR / association / rate model."""

from dataclasses import replace

import numpy as np
import pytest

from uavctl.netmodel import (
    CandidateScorer,
    LinkTables,
    Network,
    RadioConfig,
    a2g_path_loss_db,
    evaluate,
    fading_gains,
    ground_path_loss_db,
    paper_reward,
    sum_rate,
    sum_rate_batch,
)

RNG = np.random.default_rng(1234)
NET = Network(RadioConfig(), np.array([[2500.0, 2500.0]]), 200.0)
UES = RNG.uniform(0, 5000, (300, 2))
UAVS = np.array([[1000.0, 1000.0], [1200.0, 3900.0], [3600.0, 1500.0], [4100.0, 4200.0]])


def test_sum_rate_unchanged_by_permuting_ues_and_uavs():
    base = sum_rate(NET, UES, UAVS)
    assert sum_rate(NET, UES[RNG.permutation(len(UES))], UAVS) == pytest.approx(base, rel=1e-12)
    assert sum_rate(NET, UES, UAVS[[2, 0, 3, 1]]) == pytest.approx(base, rel=1e-12)


def test_fading_permutes_with_the_base_stations():
    h = fading_gains(7, 3, len(UES), 5)
    perm = [2, 0, 3, 1]
    h_perm = np.concatenate([h[:, perm], h[:, 4:]], axis=1)
    assert sum_rate(NET, UES, UAVS[perm], h_perm) == pytest.approx(sum_rate(NET, UES, UAVS, h))


def test_association_is_nearest_eligible():
    snap = evaluate(NET, UES, UAVS)
    pl = a2g_path_loss_db(200.0, np.linalg.norm(UES[:, None] - UAVS[None], axis=2), NET.radio.a2g)
    for i, ue in enumerate(UES):
        options = [(np.linalg.norm(ue - NET.gbs_xy_m[0]), 4)]
        options += [(np.linalg.norm(ue - UAVS[j]), j) for j in range(4) if pl[i, j] <= 103.0]
        assert snap.serving_bs[i] == min(options)[1]
    assert snap.ues_per_bs(5).sum() == len(UES)  # C3: exactly one server each


def test_more_uav_power_never_lowers_the_served_snr():
    lone = Network(replace(RadioConfig(), noise_dbm_per_hz=-174.0), np.zeros((0, 2)), 200.0)
    near = RNG.uniform(900, 1100, (50, 2))
    low = evaluate(lone, near, UAVS[:1])
    high = evaluate(
        Network(replace(lone.radio, uav_tx_dbm=40.0), lone.gbs_xy_m, 200.0), near, UAVS[:1]
    )
    served = low.serving_bs == 0
    assert served.all()
    assert np.all(high.sinr_db[served] >= low.sinr_db[served])
    assert np.allclose(high.sinr_db - low.sinr_db, 3.0)


def test_fading_is_reproducible_and_exponential():
    a = fading_gains(3, 10, 400, 5)
    assert np.array_equal(a, fading_gains(3, 10, 400, 5))
    assert not np.array_equal(a, fading_gains(3, 11, 400, 5))
    big = fading_gains(1, 0, 20000, 5)
    assert big.mean() == pytest.approx(1.0, abs=0.02)  # Exp(1): mean 1, variance 1
    assert big.var() == pytest.approx(1.0, abs=0.05)
    assert fading_gains(1, 0, 10, 5, "none") is None


def test_split_spectrum_removes_cross_tier_interference():
    split = Network(replace(NET.radio, spectrum="split"), NET.gbs_xy_m, 200.0)
    assert sum_rate(split, UES, UAVS) > sum_rate(NET, UES, UAVS)
    shared_snap, split_snap = evaluate(NET, UES, UAVS), evaluate(split, UES, UAVS)
    assert np.array_equal(shared_snap.serving_bs, split_snap.serving_bs)


def test_batch_and_candidate_scorer_agree_with_single_evaluation():
    batch = RNG.uniform(0, 5000, (40, 4, 2))
    single = np.array([sum_rate(NET, UES, b) for b in batch])
    assert np.allclose(sum_rate_batch(NET, UES, batch), single, rtol=1e-12)
    scorer = CandidateScorer(NET, UES, batch.reshape(-1, 2))
    configs = np.arange(160).reshape(40, 4)
    assert np.allclose(scorer.score(configs), single, rtol=1e-9)


def test_reported_heights_enter_the_path_loss():
    xyz = np.concatenate([UAVS, np.full((4, 1), 200.0)], axis=1)
    assert sum_rate(NET, UES, xyz) == pytest.approx(sum_rate(NET, UES, UAVS))
    xyz[:, 2] = 150.0
    assert sum_rate(NET, UES, xyz) != pytest.approx(sum_rate(NET, UES, UAVS))


def test_paper_numbers_ground_only_and_uavs():
    """The issue's measurements: GBS alone ≈ 0.44 Gbps; 4 UAVs lift it to ≈ 1.2–1.5 Gbps."""
    ues = np.random.default_rng(0).uniform(0, 5000, (500, 2))
    off = sum_rate(NET, ues, np.zeros((0, 2)))
    assert 0.40e9 < off < 0.48e9
    quadrants = np.array([[1250.0, 1250], [3750, 1250], [1250, 3750], [3750, 3750]])
    assert 1.1e9 < sum_rate(NET, ues, quadrants) < 1.6e9


def test_paper_reward():
    assert paper_reward(100.0, 101.0) == 1.0
    assert paper_reward(100.0, 100.0) == -0.2
    assert paper_reward(100.0, 99.0) == -1.0
    assert np.array_equal(paper_reward([1.0, 1.0], [2.0, 0.5]), [1.0, -1.0])


def test_without_gbs_a_ue_out_of_reach_is_unserved_and_permutation_invariant():
    no_gbs = Network(RadioConfig(), np.zeros((0, 2)), 200.0)
    ues = np.array([[100.0, 100.0], [4900.0, 4900.0]])  # the second is far from every UAV
    uavs = np.array([[150.0, 100.0], [300.0, 300.0]])
    snap = evaluate(no_gbs, ues, uavs)
    assert snap.serving_bs.tolist() == [0, -1]
    assert snap.rate_bps[1] == 0.0
    assert snap.ues_per_bs(2).tolist() == [1, 0]
    assert sum_rate(no_gbs, ues, uavs[::-1]) == pytest.approx(snap.sum_rate_bps)
    scorer = CandidateScorer(no_gbs, ues, uavs)
    assert scorer.score(np.array([[0, 1]]))[0] == pytest.approx(snap.sum_rate_bps)


# --- the shared link tables (`LinkTables`): one formula for numpy, torch, kernels and training --


def _tables_equal(a: LinkTables, b: LinkTables) -> None:
    for name in ("uav_dist_m", "uav_rx_mw", "uav_eligible", "gbs_dist_m", "gbs_rx_mw"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_link_tables_move_one_uav_equals_a_rebuild():
    ues = RNG.uniform(0, 5000, (3, 200, 2))  # three episodes, each its own UEs
    uavs = RNG.uniform(0, 5000, (3, 4, 2))
    links = LinkTables.build(NET, ues, uavs)
    caller_copy = uavs.copy()
    new_xy = RNG.uniform(0, 5000, (3, 2))
    links.move_uav(2, new_xy)
    np.testing.assert_array_equal(uavs, caller_copy)  # the caller's positions are not written
    moved = uavs.copy()
    moved[:, 2] = new_xy
    _tables_equal(links, LinkTables.build(NET, ues, moved))
    # and the batched tables give each episode's own evaluation
    for e in range(3):
        assert links.sum_rate_bps()[e] == pytest.approx(sum_rate(NET, ues[e], moved[e]), rel=1e-12)


def test_faded_link_tables_keep_their_gains_when_a_uav_moves():
    h = fading_gains(4, 1, len(UES), 5)
    links = LinkTables.build(NET, UES, UAVS).faded(h)
    links.move_uav(3, np.array([2000.0, 2100.0]))
    moved = UAVS.copy()
    moved[3] = [2000.0, 2100.0]
    _tables_equal(links, LinkTables.build(NET, UES, moved).faded(h))
    assert float(links.sum_rate_bps()) == pytest.approx(sum_rate(NET, UES, moved, h), rel=1e-12)
    with pytest.raises(ValueError, match="faded already"):
        links.faded(h)


def test_link_tables_move_with_a_reported_height_and_new_ues():
    links = LinkTables.build(NET, UES, UAVS)
    links.move_uav(1, np.array([1300.0, 3800.0, 150.0]))
    xyz = np.concatenate([UAVS, np.full((4, 1), 200.0)], axis=1)
    xyz[1] = [1300.0, 3800.0, 150.0]
    _tables_equal(links, LinkTables.build(NET, UES, xyz))
    new_ues = RNG.uniform(0, 5000, (120, 2))
    links.set_ues(new_ues)
    _tables_equal(links, LinkTables.build(NET, new_ues, xyz))
    assert float(links.sum_rate_bps()) == pytest.approx(sum_rate(NET, new_ues, xyz), rel=1e-12)


@pytest.mark.parametrize("spectrum", ["shared", "split"])
@pytest.mark.parametrize("n_gbs", [0, 1, 2])
def test_link_tables_on_torch_match_numpy(spectrum: str, n_gbs: int):
    import torch
    net = Network(replace(NET.radio, spectrum=spectrum), RNG.uniform(0, 5000, (n_gbs, 2)), 200.0)
    ues, uavs = RNG.uniform(0, 5000, (150, 2)), RNG.uniform(0, 5000, (8, 4, 2))
    h = fading_gains(2, 5, 150, 4 + n_gbs)
    ref = LinkTables.build(net, ues, uavs).faded(h)
    got = LinkTables.build(net, torch.as_tensor(ues), torch.as_tensor(uavs)).faded(h)
    assert got.xp.name == "torch" and isinstance(got.uav_rx_mw, torch.Tensor)
    for name in ("uav_dist_m", "uav_rx_mw", "gbs_dist_m", "gbs_rx_mw"):
        np.testing.assert_allclose(getattr(got, name).numpy(), getattr(ref, name), rtol=1e-12)
    np.testing.assert_array_equal(got.uav_eligible.numpy(), ref.uav_eligible)
    serving_t, sinr_t = got.association_sinr()
    serving, sinr = ref.association_sinr()
    np.testing.assert_array_equal(serving_t.numpy(), serving)
    np.testing.assert_allclose(sinr_t.numpy(), sinr, rtol=1e-11)
    np.testing.assert_allclose(got.sum_rate_bps().numpy(), ref.sum_rate_bps(), rtol=1e-12)
    # an incremental move on torch follows the numpy one
    ref.move_uav(0, np.array([[10.0, 20.0]] * 8))
    got.move_uav(0, torch.tensor([[10.0, 20.0]] * 8))
    np.testing.assert_allclose(got.sum_rate_bps().numpy(), ref.sum_rate_bps(), rtol=1e-12)
    f32 = LinkTables.build(net, torch.as_tensor(ues), torch.as_tensor(uavs), dtype=torch.float32)
    assert f32.sum_rate_bps().dtype == torch.float32
    want = LinkTables.build(net, ues, uavs).sum_rate_bps()
    np.testing.assert_allclose(f32.sum_rate_bps().numpy(), want, rtol=1e-4)


def test_channel_formulas_take_torch_tensors():
    import torch
    r = np.linspace(0.0, 6000.0, 101)
    for h in (200.0, np.full(101, 120.0)):
        got = a2g_path_loss_db(h if isinstance(h, float) else torch.as_tensor(h),
                               torch.as_tensor(r), NET.radio.a2g)  # fmt: skip
        np.testing.assert_allclose(got.numpy(), a2g_path_loss_db(h, r, NET.radio.a2g), rtol=1e-13)
    np.testing.assert_allclose(
        ground_path_loss_db(torch.as_tensor(r), NET.radio.ground).numpy(),
        ground_path_loss_db(r, NET.radio.ground),
        rtol=1e-13,
    )


def _tie_case(n_gbs: int, spectrum: str) -> tuple[Network, np.ndarray, np.ndarray]:
    """UEs exactly as far from a GBS as from a candidate, and candidates that coincide."""
    gbs = np.array([[2500.0, 2500.0], [600.0, 4400.0]])[:n_gbs]
    net = Network(replace(RadioConfig(), spectrum=spectrum), gbs, 200.0)
    rng = np.random.default_rng(21)
    cand = np.concatenate(
        [[[2500.0, 2700.0], [2500.0, 2700.0], [2700.0, 2500.0]], rng.uniform(0, 5000, (9, 2))]
    )
    ues = np.concatenate(
        [[[2500.0, 2600.0], [2600.0, 2500.0], [2500.0, 2800.0]], rng.uniform(0, 5000, (157, 2))]
    )
    return net, ues, cand


@pytest.mark.parametrize("spectrum", ["shared", "split"])
@pytest.mark.parametrize("n_gbs", [0, 1, 2])
def test_scorer_paths_and_kernels_match_the_shared_formula(spectrum: str, n_gbs: int):
    """The compiled kernels, the numpy and the torch scorer against `LinkTables`, with ties."""
    from uavctl.netmodel import _kernels, torch_eval

    net, ues, cand = _tie_case(n_gbs, spectrum)
    scorer = CandidateScorer(net, ues, cand)
    rng = np.random.default_rng(n_gbs)
    for n_uavs in (0, 1, 2, 3, 5):
        rows = rng.integers(0, len(cand), (60, n_uavs))
        if n_uavs >= 2:
            rows[:5, :2] = [0, 1]  # two UAVs on the same spot: ties to the lower index
        want = LinkTables.build(net, ues, cand[rows].reshape(60, n_uavs, 2)).sum_rate_bps()
        np.testing.assert_allclose(scorer._score_numpy(rows), want, rtol=1e-12)
        if _kernels.HAVE_NUMBA:
            # block products of the kernels round differently: a few 1e-12; a tie resolved the
            # wrong way would move a UE to another server, ~1e-3 of the sum
            np.testing.assert_allclose(scorer._score_numba(rows), want, rtol=1e-10)
        tscorer = torch_eval.TorchCandidateScorer(scorer, device="cpu")
        np.testing.assert_allclose(tscorer.score(rows), want, rtol=1e-12)
    # the tie cases do what the docs say: UE 0 is 100 m from the GBS and from candidate 0
    serving, _ = LinkTables.build(net, ues, cand[[0, 1]]).association_sinr()
    assert serving[0] == (2 if n_gbs else 0)  # GBS first, else the lower UAV index


@pytest.mark.parametrize("spectrum", ["shared", "split"])
@pytest.mark.parametrize("n_gbs", [0, 1, 2])
def test_score_appended_is_the_numpy_score_of_the_full_rows(spectrum: str, n_gbs: int):
    """Rows [*prefix, c] scored from the prefix's tables: the numpy score of the rows to the bit
    (same updates in the same order), the compiled one to ~1e-16 (the same steps; LLVM may
    reassociate the block products differently in two kernels), with ties, an empty prefix and
    chunks; torch agrees."""
    from uavctl.netmodel import _kernels, torch_eval

    net, ues, cand = _tie_case(n_gbs, spectrum)
    scorer = CandidateScorer(net, ues, cand)
    rng = np.random.default_rng(7 + n_gbs)
    candidates = rng.permutation(len(cand))[:75]
    candidates[:3] = [0, 1, 2]  # the tie candidates, and one the prefix already holds below
    for prefix in ([], [1], [0, 4], list(rng.integers(0, len(cand), 6))):
        rows = np.column_stack([np.tile(prefix, (len(candidates), 1)), candidates]).astype(np.intp)
        want = scorer._score_numpy(rows)
        pre, cands = np.asarray(prefix, np.intp), np.asarray(candidates, np.intp)
        for chunk in (1, 16, 64):
            got = scorer._score_appended_numpy(pre, cands, chunk_size=chunk)
            assert np.array_equal(got, want), (prefix, chunk)
        if _kernels.HAVE_NUMBA:
            for layout_uavs in (len(prefix) + 1, 9):  # a bound for more UAVs holds for fewer
                got = scorer._score_appended_numba(pre, cands, layout_uavs)
                np.testing.assert_allclose(got, scorer._score_numba(rows), rtol=1e-14, atol=0)
        np.testing.assert_allclose(scorer.score_appended(prefix, candidates), want, rtol=1e-10)
        tscorer = torch_eval.TorchCandidateScorer(scorer, device="cpu")
        np.testing.assert_allclose(tscorer.score_appended(prefix, candidates), want, rtol=1e-12)
    with pytest.raises(IndexError, match="candidates"):
        scorer.score_appended([0], [len(cand)])
