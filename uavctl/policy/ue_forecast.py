"""A bundle's UE forecast: the policy sees each UE where it will be, not where it is.

`constant-velocity` (the only kind): at instant t each UE is seen at
x(t) + L · (x(t) − x(t − W)) / W, clipped to the area, with L = `lead_instants` and W =
`history_instants`; until the snapshot of t − W is known (the first W instants of a run, or
after a gap) the UEs are seen as they are. Everything the policy reads of the UEs is taken on
the forecast: the UE counts, the motion inputs (their history is the forecasts'), and, with
`move_gains_on = "forecast"` (the default), the move gains and so the action filter's margin
too. With `move_gains_on = "present"` the move gains (the network's inputs and the filter's
margin) are scored on the UEs where they are: the UAVs head for where the crowd will be, but a
move that loses sum rate now by more than the margin is not taken (the lead no longer takes a
UAV out of a crowd before it leaves). `guard_on` sets the filter's gains apart from the
network's: with `move_gains_on = "forecast"` and `guard_on = "present"` the network reads
every input on the forecast and only the filter the present (the gains are then scored twice
a decision). Only the past of the walk is read.

Why: a policy trained with a γ = 0.9 value sees about ten instants ahead, but a UAV has to leave
about fifty instants before a gathering crowd arrives to be there in time. The forecast lets the
same network lead a crowd that keeps its heading; a random walker's forecast moves little,
since its displacement over W instants averages out (docs/dqn.md, "Leading the crowd").

policy.json: `"ue_forecast": {"kind": "constant-velocity", "lead_instants": 20,
"history_instants": 30, "move_gains_on": "present"}` (`move_gains_on` absent: "forecast").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

KINDS = ("constant-velocity",)
GAINS_ON = ("forecast", "present")  # where the move gains are scored
MAX_INSTANTS = 100  # a lead or history beyond this is a typo, not a forecast


class UEForecastError(ValueError):
    """A UE forecast that is malformed."""


@dataclass(frozen=True)
class UEForecast:
    """The forecast's settings (what policy.json records)."""

    lead_instants: int
    history_instants: int
    move_gains_on: str = "forecast"  # the network's move-gain inputs
    guard_on: str | None = None  # the action filter's gains; None: where move_gains_on says

    kind = "constant-velocity"

    def __post_init__(self) -> None:
        for name in ("move_gains_on", "guard_on"):
            value = getattr(self, name)
            if not (value in GAINS_ON or (name == "guard_on" and value is None)):
                raise UEForecastError(
                    f"field ue_forecast.{name} = {value!r}: must be one of {list(GAINS_ON)}"
                )
        for name in ("lead_instants", "history_instants"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int)
                or not 1 <= value <= MAX_INSTANTS
            ):
                raise UEForecastError(
                    f"field ue_forecast.{name} = {value!r}: must be an integer in "
                    f"1..{MAX_INSTANTS} (instants)"
                )

    @property
    def guard_gains_on(self) -> str:
        """Where the action filter's gains are scored."""
        return self.guard_on if self.guard_on is not None else self.move_gains_on

    @property
    def scores_present(self) -> bool:
        """Whether any gains are scored on the present UEs (the encoding must end with them)."""
        return "present" in (self.move_gains_on, self.guard_gains_on)

    def present_field_unfit(self, ends_with_move_gains: bool) -> str | None:
        """The field that scores gains on the present UEs for an encoding that does not end
        with the move gains (`ObservationSpec.ends_with_move_gains`), or None if it fits."""
        if ends_with_move_gains or not self.scores_present:
            return None
        return "move_gains_on" if self.move_gains_on == "present" else "guard_on"

    @classmethod
    def from_json(cls, data: Any) -> UEForecast:
        if not isinstance(data, dict):
            raise UEForecastError(f"field ue_forecast = {data!r} must be an object")
        if data.get("kind") not in KINDS:
            raise UEForecastError(
                f"field ue_forecast.kind = {data.get('kind')!r} is not known (known: {list(KINDS)})"
            )
        known = {"kind", "lead_instants", "history_instants", "move_gains_on", "guard_on"}
        unknown = set(data) - known
        if unknown:
            raise UEForecastError(f"field ue_forecast has unknown key(s) {sorted(unknown)}")
        return cls(
            data.get("lead_instants"),  # type: ignore[arg-type]
            data.get("history_instants"),  # type: ignore[arg-type]
            data.get("move_gains_on", "forecast"),  # type: ignore[arg-type]
            data.get("guard_on"),
        )

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "kind": self.kind,
            "lead_instants": self.lead_instants,
            "history_instants": self.history_instants,
        }
        if self.move_gains_on != "forecast":  # the bundles written before it stay as they are
            out["move_gains_on"] = self.move_gains_on
        if self.guard_gains_on != self.move_gains_on:
            out["guard_on"] = self.guard_gains_on
        return out

    def forecaster(self, area_m: tuple[float, float]) -> UEForecaster:
        """A fresh forecaster for one run over an area of `area_m` (width, height)."""
        return UEForecaster(self, area_m)


class UEForecaster:
    """The UE snapshots of one run's last `history_instants` instants, and the forecast.

    `seen(instant, ue)` each instant → the UEs as the policy sees them. A repeated instant gives
    the same forecast (the snapshot is kept once); an earlier instant starts a new run. The UEs
    must keep their order between instants."""

    def __init__(self, forecast: UEForecast, area_m: tuple[float, float]) -> None:
        self.forecast = forecast
        self.area_m = np.asarray(area_m, dtype=np.float64)
        self._snapshots: dict[int, NDArray[np.float64]] = {}
        self.forecasts = 0  # instants at which a forecast (not the present) was seen

    def reset(self) -> None:
        """A new run: no history (the first W instants are seen as they are again)."""
        self._snapshots.clear()
        self.forecasts = 0

    def seen(self, instant: int, ue_xy_m: ArrayLike) -> NDArray[np.float64]:
        t, w = int(instant), self.forecast.history_instants
        ue = np.array(ue_xy_m, dtype=np.float64)[..., :2]
        if self._snapshots and t < max(self._snapshots):
            self._snapshots.clear()  # an earlier instant: a new run
        new = t not in self._snapshots
        if new:
            self._snapshots[t] = ue
            for k in [k for k in self._snapshots if k < t - w]:
                del self._snapshots[k]
        then = self._snapshots.get(t - w)
        if then is None or then.shape != ue.shape:
            return ue
        self.forecasts += int(new)
        velocity = (ue - then) / w  # m an instant, per UE
        out: NDArray[np.float64] = np.clip(
            ue + self.forecast.lead_instants * velocity, 0.0, self.area_m
        )
        return out
