"""`sequential_rewards` (incremental link tables) against scoring every stage afresh."""

from __future__ import annotations

import numpy as np
import pytest

from uavctl.netmodel.mobility import MOVES
from uavctl.netmodel.reward import sequential_rewards, sequential_rewards_reference
from uavctl.scenario import load_scenario


@pytest.mark.parametrize("name", ["paper", "large"])
@pytest.mark.parametrize("faded", [False, True])
@pytest.mark.parametrize("reward", ["paper", "rate-change"])
def test_incremental_stages_equal_fresh_scoring(name: str, faded: bool, reward: str) -> None:
    scenario = load_scenario(name)
    network = scenario.network()
    rng = np.random.default_rng(7)
    m = scenario.n_uavs
    ue = rng.uniform(0, [scenario.width_m, scenario.height_m], (scenario.n_ues, 2))
    before = rng.uniform(0, [scenario.width_m, scenario.height_m], (m, 2))
    after = before + MOVES[rng.integers(0, 5, m)] * scenario.uav_step_m
    fading = rng.exponential(1.0, (scenario.n_ues, m + network.n_gbs)) if faded else None
    got_r, got_rates = sequential_rewards(network, ue, before, after, fading, reward)
    ref_r, ref_rates = sequential_rewards_reference(network, ue, before, after, fading, reward)
    np.testing.assert_allclose(got_rates, ref_rates, rtol=1e-12)
    np.testing.assert_array_equal(got_r, ref_r)
    assert len(set(got_rates.tolist())) > 1  # the moves change the sum rate
