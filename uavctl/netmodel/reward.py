"""The paper's reward: +1 if the sum rate rises, −0.2 if it stays the same, −1 if it falls."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavctl.netmodel._xp import NUMPY
from uavctl.netmodel.links import LinkTables
from uavctl.netmodel.network import Network, sum_rate_batch

REWARD_RISE = 1.0
REWARD_SAME = -0.2
REWARD_FALL = -1.0
# "The same" means a relative change below this: fading-free sum rates of an unchanged
# configuration agree to ~1e-15, while one 50 m move changes the sum rate by ~1e-4 or more.
SAME_RELATIVE_TOLERANCE = 1e-6


def relative_change(previous_bps: ArrayLike, current_bps: ArrayLike) -> NDArray[np.float64]:
    """(current − previous) / |previous|, elementwise (a zero previous counts as 1e-300): what
    every sum-rate reward and move gain is a function of."""
    prev = np.asarray(previous_bps, dtype=np.float64)
    cur = np.asarray(current_bps, dtype=np.float64)
    out: NDArray[np.float64] = (cur - prev) / np.maximum(np.abs(prev), 1e-300)
    return out


def paper_reward(
    previous_bps: ArrayLike, current_bps: ArrayLike, rel_tolerance: float = SAME_RELATIVE_TOLERANCE
) -> NDArray[np.float64]:
    """Elementwise reward for a change of sum rate from `previous_bps` to `current_bps`."""
    change = relative_change(previous_bps, current_bps)
    return np.where(
        change > rel_tolerance,
        REWARD_RISE,
        np.where(change < -rel_tolerance, REWARD_FALL, REWARD_SAME),
    )


RATE_CHANGE_SCALE = 100.0  # a 1 % sum-rate change scores 1.0
RATE_CHANGE_CLIP = 10.0


def rate_change_reward(previous_bps: ArrayLike, current_bps: ArrayLike) -> NDArray[np.float64]:
    """The size of the change, not its sign: 100 × the relative sum-rate change, clipped to ±10.

    Unlike the paper's ±1, a move that gains 5 % of the sum rate is worth 50 moves gaining
    0.1 %, so the value function ranks moves by what they gain."""
    prev = np.asarray(previous_bps, dtype=np.float64)
    cur = np.asarray(current_bps, dtype=np.float64)
    change = (cur - prev) / np.maximum(np.abs(prev), 1e-300)
    return np.clip(RATE_CHANGE_SCALE * change, -RATE_CHANGE_CLIP, RATE_CHANGE_CLIP)


# the paper's fleet size: fleet-agnostic policies see rate changes on its scale
REFERENCE_FLEET_UAVS = 4


def fleet_scaled(rate_change: ArrayLike, n_uavs: int) -> NDArray[np.float64]:
    """A `rate_change_reward` × M / 4, clipped again to ±10: one UAV's move changes the sum rate
    of an M-UAV fleet by about 4/M of what it does in the paper's fleet of 4, so this puts every
    fleet on the paper's scale (M = 4 unchanged). The `dqn-fleet` reward and `ego-set` v2's move
    gains."""
    scaled = np.asarray(rate_change, dtype=np.float64) * (n_uavs / REFERENCE_FLEET_UAVS)
    return np.clip(scaled, -RATE_CHANGE_CLIP, RATE_CHANGE_CLIP)


# reward name (a bundle's `training.reward`) -> function of (sum rate before, after)
REWARDS = {"paper": paper_reward, "rate-change": rate_change_reward}


def sequential_rewards(
    network: Network,
    ue_xy_m: ArrayLike,
    before_xy_m: ArrayLike,
    after_xy_m: ArrayLike,
    fading: NDArray[np.float64] | None = None,
    reward: str = "paper",
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-UAV paper rewards when the UAVs move one after another on one UE snapshot.

    UAV j's reward compares the sum rate with UAVs 0..j−1 already at `after` and j..M−1 still at
    `before`, against the same with UAV j moved too. Returns (rewards (M,), sum rates (M+1,)):
    the sum rate before any move, then after each UAV's move.
    """
    before = np.asarray(before_xy_m, dtype=np.float64)
    after = np.asarray(after_xy_m, dtype=np.float64)
    n_uav = before.shape[0]
    # one set of link tables, one UAV column recomputed per stage (`LinkTables.move_uav`): M
    # column path losses instead of (M + 1)·M, the same numbers as scoring every stage afresh
    ue = np.asarray(ue_xy_m, dtype=np.float64).reshape(-1, 2)
    links = LinkTables.build(network, ue, before, xp=NUMPY).faded(fading)
    rates = np.empty(n_uav + 1)
    rates[0] = float(links.sum_rate_bps())
    for j in range(n_uav):
        links.move_uav(j, after[j])
        rates[j + 1] = float(links.sum_rate_bps())
    return REWARDS[reward](rates[:-1], rates[1:]), rates


def sequential_rewards_reference(
    network: Network,
    ue_xy_m: ArrayLike,
    before_xy_m: ArrayLike,
    after_xy_m: ArrayLike,
    fading: NDArray[np.float64] | None = None,
    reward: str = "paper",
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """`sequential_rewards` by scoring all M + 1 stages afresh (the tests' reference)."""
    before = np.asarray(before_xy_m, dtype=np.float64)
    after = np.asarray(after_xy_m, dtype=np.float64)
    n_uav = before.shape[0]
    stages = np.repeat(before[None], n_uav + 1, axis=0)
    for j in range(n_uav):
        stages[j + 1 :, j] = after[j]
    rates = sum_rate_batch(network, ue_xy_m, stages, fading)
    return REWARDS[reward](rates[:-1], rates[1:]), rates
