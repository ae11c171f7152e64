"""A bundle's action filter: which of the five moves its greedy choice may pick from.

`gain-margin` (the only kind): a UAV may take only a move whose immediate sum-rate gain is
within `max_loss_pct` percentage points of its best move's gain. The gains are the ones the
policy already sees (`ego` v3's `move_gain` component: each move alone, the others in place, on
the mean channel, as 100 × the relative change clipped to ±10, / 10; `ego-set` v2's are × M/4
first, so that for a fleet-agnostic policy the margin is in points × 4/M). Among the moves
left, the Q-values choose as before.

Why: a Q-network trained on one crowd schedule also learns moves that only pay on that schedule
(to fly toward where that crowd would gather). On a crowd it never saw, those moves cost sum rate
now and never pay back. The margin lets the network give up a little now to be in place later,
as it has to where a crowd gathers, and stops it giving up a lot (docs/dqn.md).

policy.json: `"action_filter": {"kind": "gain-margin", "max_loss_pct": 0.5}`.

`max_scored_links` (optional): a compute budget. Scoring the moves costs M·5·U link
evaluations an instant (M UAVs, U UEs: 10 000 on the paper fleet, 6.4 million for 64 UAVs over
20 000 UEs, ~0.3 s). Where M·5·U is above the budget the gains are not computed and the filter
does not apply: every UAV takes its network's greedy move. Only for a network that does not read
the gains (`ego-set` v2 over a v1 deep set, whose `unread_dim` skips them), so that its
input is the same either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavctl.netmodel.reward import RATE_CHANGE_CLIP, RATE_CHANGE_SCALE
from uavctl.policy.observation import ObservationSpec

GAIN_COMPONENT = "move_gain"
KINDS = ("gain-margin",)


def pct_on_gain_scale(pct: float) -> float:
    """A margin in percentage points on the move gains' scale (RATE_CHANGE_SCALE × relative
    change / RATE_CHANGE_CLIP): 0.5 points = 0.05."""
    return float(pct) / 100.0 * RATE_CHANGE_SCALE / RATE_CHANGE_CLIP


class ActionFilterError(ValueError):
    """An action filter that is malformed or does not fit the bundle's observation."""


@dataclass(frozen=True)
class GainMargin:
    """Moves within `max_loss_pct` points of the best move's immediate gain."""

    max_loss_pct: float
    gain_start: int  # where the five move gains sit in the observation row
    # above M·5·U link evaluations an instant the gains are not scored (module docstring)
    max_scored_links: int | None = None

    kind = "gain-margin"

    @classmethod
    def for_observation(
        cls,
        max_loss_pct: float,
        observation: ObservationSpec,
        max_scored_links: int | None = None,
    ) -> GainMargin:
        loss = float(max_loss_pct)
        if not (math.isfinite(loss) and loss > 0.0):
            raise ActionFilterError(
                f"field action_filter.max_loss_pct = {max_loss_pct!r}: must be a number > 0"
            )
        if max_scored_links is not None and (
            isinstance(max_scored_links, bool)
            or not isinstance(max_scored_links, int)
            or max_scored_links <= 0
        ):
            raise ActionFilterError(
                f"field action_filter.max_scored_links = {max_scored_links!r}: must be an "
                "integer > 0 (link evaluations an instant)"
            )
        start = 0
        for component in observation.components:
            if component.name == GAIN_COMPONENT:
                if component.size != 5:
                    break
                return cls(loss, start, max_scored_links)
            start += component.size
        raise ActionFilterError(
            f"field action_filter.kind = 'gain-margin' needs the move gains in the observation, "
            f"but encoding {observation.encoding!r} v{observation.version} has no "
            f"{GAIN_COMPONENT!r} component (ego v3 and ego-set v2 have it)"
        )

    @classmethod
    def from_json(cls, data: Any, observation: ObservationSpec) -> GainMargin:
        if not isinstance(data, dict):
            raise ActionFilterError(f"field action_filter = {data!r} must be an object")
        if data.get("kind") not in KINDS:
            raise ActionFilterError(
                f"field action_filter.kind = {data.get('kind')!r} is not known (known: "
                f"{list(KINDS)})"
            )
        unknown = set(data) - {"kind", "max_loss_pct", "max_scored_links"}
        if unknown:
            raise ActionFilterError(f"field action_filter has unknown key(s) {sorted(unknown)}")
        value = data.get("max_loss_pct")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ActionFilterError(
                f"field action_filter.max_loss_pct = {value!r}: must be a number > 0"
            )
        return cls.for_observation(value, observation, data.get("max_scored_links"))

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind, "max_loss_pct": self.max_loss_pct}
        if self.max_scored_links is not None:
            out["max_scored_links"] = self.max_scored_links
        return out

    def scores(self, n_uavs: int, n_ues: int) -> bool:
        """Whether the moves are scored (and the filter applies) for this fleet and UE count."""
        links = int(n_uavs) * 5 * int(n_ues)
        return self.max_scored_links is None or links <= self.max_scored_links

    @property
    def margin(self) -> float:
        """The margin on the observation's gain scale (RATE_CHANGE_SCALE × relative change /
        RATE_CHANGE_CLIP): 0.5 points = 0.05."""
        return pct_on_gain_scale(self.max_loss_pct)

    def allowed(self, observations: NDArray[np.float32]) -> NDArray[np.bool_]:
        """(M, obs_dim) → (M, 5): True where a move is within the margin (the best always is)."""
        return self.allowed_by_gains(observations[:, self.gain_start : self.gain_start + 5])

    def allowed_by_gains(self, gains: NDArray[np.float32]) -> NDArray[np.bool_]:
        """(M, 5) move gains on the observation's scale → `allowed`'s mask."""
        gain = np.asarray(gains, np.float32)
        return gain >= gain.max(axis=1, keepdims=True) - np.float32(self.margin)

    def choose(
        self, q_values: NDArray[np.float32], observations: NDArray[np.float32]
    ) -> NDArray[np.int64]:
        """The greedy action per UAV among the allowed moves."""
        return self.choose_by_gains(
            q_values, observations[:, self.gain_start : self.gain_start + 5]
        )

    def choose_by_gains(
        self, q_values: NDArray[np.float32], gains: NDArray[np.float32]
    ) -> NDArray[np.int64]:
        """`choose` on gains other than the observation's (a forecast bundle's `guard_on`)."""
        masked = np.where(self.allowed_by_gains(gains), q_values, -np.inf)
        return np.argmax(masked, axis=1).astype(np.int64)
