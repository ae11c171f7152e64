"""Other UE forecasts than the shipped constant velocity, measured around the same bundle
(docs/dqn.md, "Leading the crowd"). Not a product planner: it asks whether a forecast that
tells a crowd's flow from a random walker's noise, or one that notices a crowd stopping, leads
the crowd better.

- `cv`: the product's `constant-velocity` forecast (`uavctl.policy.ue_forecast`), each UE at
  x(t) + L·(x(t) − x(t − W))/W. The reference row.
- `flow:C`: the same, with each UE's velocity replaced by the mean velocity of the UEs in its
  C m cell (a grid over the area): a random walker's own displacement is noise, the crowd's
  flow through a cell is not, so the lead can be longer before noise moves the counts.
- `gated`: each UE's lead scaled by how much of its long-window velocity it kept over the last
  W/2 instants (clipped to 0..1): a UE that has stopped is seen where it is.

Every kind reads only the walk's past; until W instants are known the UEs are seen as they are.

    python bench/flow_forecast.py --seeds 4 5 6 7 8 9 10 11 12 --kind cv flow:500 gated \
        --lead-instants 5 10 --history-instants 10
"""

from __future__ import annotations

import numpy as np
from rule_walks import Walks, parser

from uavctl.planners import PlanningContext, make_planner
from uavctl.policy.ue_forecast import UEForecast


class ForecastRule:
    """A bundle's planner that sees the UEs at one of the forecasts above."""

    uses_future_walk = False

    def __init__(
        self, inner: object, ctx: PlanningContext, kind: str, lead: int, history: int
    ) -> None:
        self.inner = inner
        self.area = np.array([ctx.area_width_m, ctx.area_height_m])
        self.kind, self.lead, self.history = kind, int(lead), int(history)
        self.cell_m = float(kind.split(":")[1]) if kind.startswith("flow:") else 0.0
        self.product = UEForecast(self.lead, self.history).forecaster(tuple(self.area))
        self.past: list[np.ndarray] = []
        self.forecasts = 0

    def reset(self, initial_uav_xy_m: np.ndarray) -> None:
        self.past = []
        self.product.reset()
        self.inner.reset(initial_uav_xy_m)  # type: ignore[attr-defined]

    def _velocity(self, ue: np.ndarray) -> np.ndarray:
        w = self.history
        v = (ue - self.past[0]) / w  # m an instant, per UE
        if self.cell_m > 0.0:
            n_x = int(np.ceil(self.area[0] / self.cell_m))
            n_y = int(np.ceil(self.area[1] / self.cell_m))
            ix = np.clip((ue[:, 0] // self.cell_m).astype(int), 0, n_x - 1)
            iy = np.clip((ue[:, 1] // self.cell_m).astype(int), 0, n_y - 1)
            cell = ix * n_y + iy
            count = np.bincount(cell, minlength=n_x * n_y)
            vx = np.bincount(cell, v[:, 0], minlength=n_x * n_y) / np.maximum(count, 1)
            vy = np.bincount(cell, v[:, 1], minlength=n_x * n_y) / np.maximum(count, 1)
            v = np.stack([vx[cell], vy[cell]], axis=1)
        elif self.kind == "gated":
            half = w // 2
            recent = (ue - self.past[w - half]) / half
            speed2 = np.einsum("ij,ij->i", v, v)
            kept = np.einsum("ij,ij->i", recent, v) / np.maximum(speed2, 1e-9)
            v = v * np.clip(kept, 0.0, 1.0)[:, None]
        return v

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        ue = np.asarray(ue_xy_m, dtype=np.float64)[:, :2]
        if self.kind == "cv":
            seen = self.product.seen(instant, ue)
            self.forecasts = self.product.forecasts
            return self.inner.plan(seen, uav_xy_m, instant)  # type: ignore[attr-defined]
        self.past.append(ue.copy())
        self.past = self.past[-(self.history + 1) :]
        seen = ue
        if len(self.past) > self.history:
            seen = np.clip(ue + self.lead * self._velocity(ue), 0.0, self.area)
            self.forecasts += 1
        return self.inner.plan(seen, uav_xy_m, instant)  # type: ignore[attr-defined]


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__, "policies/dqn-gain-guard")
    ap.add_argument("--kind", nargs="+", default=["cv", "flow:500", "gated"])
    ap.add_argument("--lead-instants", type=int, nargs="+", default=[5, 10])
    ap.add_argument("--history-instants", type=int, nargs="+", default=[10])
    a = ap.parse_args(argv)
    for kind in a.kind:
        if not (kind in ("cv", "gated") or kind.startswith("flow:")):
            ap.error(f"--kind {kind!r}: one of cv, gated, flow:CELL_M")
    walks = Walks(ap, a)
    ctx, sc = walks.ctx, walks.scenario
    for kind in a.kind:
        for lead in a.lead_instants:
            for history in a.history_instants:
                walks.measure(
                    f"{kind},L={lead},W={history}",
                    lambda kind=kind, lead=lead, history=history: ForecastRule(
                        make_planner(f"dqn:{a.bundle}", ctx, sc), ctx, kind, lead, history
                    ),
                    "forecasts",
                )
    return walks.write()


if __name__ == "__main__":
    raise SystemExit(main())
