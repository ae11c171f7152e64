"""Invariants of the SINR / association / rate model."""

from dataclasses import replace

import numpy as np
import pytest

from uavctl.netmodel import (
    CandidateScorer,
    Network,
    RadioConfig,
    a2g_path_loss_db,
    evaluate,
    fading_gains,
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
