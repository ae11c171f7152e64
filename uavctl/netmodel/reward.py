"""The paper's reward: +1 if the sum rate rises, −0.2 if it stays the same, −1 if it falls."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

REWARD_RISE = 1.0
REWARD_SAME = -0.2
REWARD_FALL = -1.0
# "The same" means a relative change below this: fading-free sum rates of an unchanged
# configuration agree to ~1e-15, while one 50 m move changes the sum rate by ~1e-4 or more.
SAME_RELATIVE_TOLERANCE = 1e-6


def paper_reward(
    previous_bps: ArrayLike, current_bps: ArrayLike, rel_tolerance: float = SAME_RELATIVE_TOLERANCE
) -> NDArray[np.float64]:
    """Elementwise reward for a change of sum rate from `previous_bps` to `current_bps`."""
    prev = np.asarray(previous_bps, dtype=np.float64)
    cur = np.asarray(current_bps, dtype=np.float64)
    change = (cur - prev) / np.maximum(np.abs(prev), 1e-300)
    return np.where(
        change > rel_tolerance,
        REWARD_RISE,
        np.where(change < -rel_tolerance, REWARD_FALL, REWARD_SAME),
    )
