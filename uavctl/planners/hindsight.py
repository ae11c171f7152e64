"""How a planner that knows the future (an oracle, a reference) receives the evaluated walk.

Ordinary planners see one UE snapshot per instant (`Planner.plan`). A hindsight planner
(`uses_future_walk = True`) is also handed the whole UE trajectory of the evaluated walk, once,
after `reset` and before the first instant: `prepare(FutureWalk)`. Evaluation harnesses
(`uavctl.evaluation.run_planner`, `uavctl.train.evaluate.run_trace`) call `give_future_walk`;
a controller flying real vehicles never does, so such a planner refuses to plan there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from uavctl.planners.base import FloatArray


@dataclass(frozen=True)
class FutureWalk:
    """The whole evaluated walk: UE positions (T, U, 2) at every instant of the horizon."""

    ue_xy_m: FloatArray

    @property
    def instants(self) -> int:
        return int(self.ue_xy_m.shape[0])


class NoFutureWalkError(RuntimeError):
    """A hindsight planner was asked to plan without the future walk (e.g. in flight)."""


def uses_future_walk(planner: Any) -> bool:
    return bool(getattr(planner, "uses_future_walk", False))


def give_future_walk(planner: Any, ue_xy_m: FloatArray) -> None:
    """Hand the evaluated walk to a hindsight planner (no-op for every other planner)."""
    if uses_future_walk(planner):
        planner.prepare(FutureWalk(np.asarray(ue_xy_m, dtype=np.float64)))


def planner_extras(planner: Any) -> dict[str, float]:
    """Numbers a planner reports about itself after a horizon (e.g. the oracle's solve time)."""
    extras = getattr(planner, "extra_metrics", None)
    return dict(extras) if isinstance(extras, dict) else {}
