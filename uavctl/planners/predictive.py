"""`predictive[:H]`: a causal receding-horizon route planner (model-predictive control).

What the route oracle does with the whole future walk, done with a forecast of the next H
instants made from the past alone, re-planned every instant:

1. forecast: each UE keeps its mean velocity over the last `history` instants (constant-velocity
   extrapolation, clipped to the area): ue(t + h) = ue(t) + h·v̂, h = 0 … H − 1; h = 0 is the
   snapshot itself, the only exact one;
2. plan: every UAV's route over the next H instants, one step (or stay) per instant, solved
   exactly by dynamic programming over a window of its step lattice (the cells it can reach in
   H steps) with the other UAVs on their planned routes, one coordinate pass over the UAVs,
   warm-started from the previous instant's plan moved on by one instant; instant t + h weighs
   `discount`^h (the forecast gets worse with h);
3. act: every UAV takes the first step of its plan.

It reads only the UE snapshots it is shown, in order: a flight controller can fly it (causal,
unlike `route-oracle`). It is a reference a learned policy is measured against, and a possible
teacher; a decision costs ~H³ cell evaluations per UAV, far above the 1 ms of a policy.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from uavctl.planners.base import FloatArray, Planner, PlanningContext
from uavctl.planners.lattice import LATTICE_MOVES, OneUAVScorer, StepLattice
from uavctl.planners.registry import int_argument, register_planner
from uavctl.planners.route_oracle import backward_moves

# tuned on the paper's walks 101–102, never on evaluated walks (docs/dqn.md)
DEFAULT_HORIZON = 12  # instants planned exactly ahead
DEFAULT_HISTORY = 6  # instants over which each UE's velocity is averaged
DEFAULT_DISCOUNT = 0.99
DEFAULT_DAMPING = 10.0  # instants: the forecast's velocity decays (a UE stops somewhere)
DEFAULT_LONG_HORIZON = 100  # instants after the exact horizon, planned coarsely
DEFAULT_COARSE_STEPS = 10  # coarse cells and macro-instants of this many steps


def forecast_ues(
    history_xy_m: list[FloatArray],
    horizon: int,
    width_m: float,
    height_m: float,
    damping_instants: float = math.inf,
) -> FloatArray:
    """(horizon, U, 2) UE positions at t, t + 1, … from snapshots up to t (oldest first): the
    mean velocity over the snapshots given, decaying with time constant `damping_instants`
    (a UE stops somewhere: it goes at most v·τ further), clipped to the area."""
    now = history_xy_m[-1]
    span = len(history_xy_m) - 1
    velocity = (now - history_xy_m[0]) / span if span > 0 else np.zeros_like(now)
    h = np.arange(horizon, dtype=np.float64)
    if math.isfinite(damping_instants):
        h = damping_instants * (1.0 - np.exp(-h / damping_instants))
    steps = h[:, None, None]
    out = now[None] + steps * velocity[None]
    np.clip(out[..., 0], 0.0, width_m, out=out[..., 0])
    np.clip(out[..., 1], 0.0, height_m, out=out[..., 1])
    return out


class _Window:
    """The cells of a UAV's step lattice within `radius` steps (per axis) of its position."""

    def __init__(self, lattice: StepLattice, centre_xy_m: FloatArray, radius: int) -> None:
        c = lattice.index_of(centre_xy_m)
        ci, ck = c % lattice.nx, c // lattice.nx
        i_lo, i_hi = max(ci - radius, 0), min(ci + radius, lattice.nx - 1)
        k_lo, k_hi = max(ck - radius, 0), min(ck + radius, lattice.ny - 1)
        self.lattice = StepLattice(
            lattice.x0_m + i_lo * lattice.step_m,
            lattice.y0_m + k_lo * lattice.step_m,
            lattice.step_m,
            i_hi - i_lo + 1,
            k_hi - k_lo + 1,
        )
        self.start = (ck - k_lo) * self.lattice.nx + (ci - i_lo)
        xy = self.lattice.cells_xy_m()
        self.cells_x = np.ascontiguousarray(xy[:, 0])
        self.cells_y = np.ascontiguousarray(xy[:, 1])
        self.steps = self.lattice.manhattan_from(self.start)


@register_planner(
    "predictive",
    "causal reference: receding-horizon route DP on the step lattice over a constant-velocity "
    "forecast of the UEs, H instants ahead (default 12)",
    argument="H",
)
class PredictivePlanner(Planner):
    """`predictive[:H]` (see the module docstring)."""

    name = "predictive"

    def __init__(
        self,
        context: PlanningContext,
        horizon: int = DEFAULT_HORIZON,
        history: int = DEFAULT_HISTORY,
        discount: float = DEFAULT_DISCOUNT,
        passes: int = 1,
        damping_instants: float = DEFAULT_DAMPING,
        long_horizon: int = DEFAULT_LONG_HORIZON,
        coarse_steps: int = DEFAULT_COARSE_STEPS,
    ) -> None:
        super().__init__(context)
        if horizon < 1:
            raise ValueError(f"predictive: horizon must be ≥ 1 instant, got {horizon}")
        if history < 1:
            raise ValueError(f"predictive: history must be ≥ 1 instant, got {history}")
        if not 0.0 < discount <= 1.0:
            raise ValueError(f"predictive: discount must be in (0, 1], got {discount}")
        if passes < 1 or coarse_steps < 1 or long_horizon < 0:
            raise ValueError(
                f"predictive: need passes ≥ 1, coarse_steps ≥ 1 and long_horizon ≥ 0, got "
                f"{passes}, {coarse_steps}, {long_horizon}"
            )
        self.horizon = int(horizon)
        self.discount = float(discount)
        self.width_m = float(context.area_width_m)
        self.height_m = float(context.area_height_m)
        self.step_m = float(context.step_m)
        self._snapshots: deque[FloatArray] = deque(maxlen=int(history) + 1)
        self._plan: FloatArray | None = None  # (H, M, 2) from the last instant
        self._weights = self.discount ** np.arange(self.horizon, dtype=np.float64)
        self.passes = int(passes)
        self.damping_instants = float(damping_instants)
        # beyond the horizon: a coarse DP (cells and macro-instants of `coarse_steps` steps)
        # over `long_horizon` more instants, its value to go the fine plan's terminal value
        self.long_horizon = int(long_horizon)
        self.coarse_steps = int(coarse_steps)
        self._scorer: OneUAVScorer | None = None

    @classmethod
    def from_spec(
        cls, context: PlanningContext, scenario: object, argument: str | None
    ) -> PredictivePlanner:
        if argument is None:
            return cls(context)
        # a forecast past the episode's end plans for instants that never come, at ~H³ cell
        # evaluations per UAV and decision
        limit = context.instants
        horizon = int_argument(argument, 1, limit)
        if horizon is None:
            raise ValueError(
                f"predictive:{argument}: H must be an integer in 1 … {limit}, the scenario's "
                f"T = {limit} instants (the planned horizon; default {DEFAULT_HORIZON}), e.g. "
                "predictive:12"
            )
        return cls(context, horizon=horizon)

    def reset(self, initial_uav_xy_m: FloatArray) -> None:
        self._snapshots.clear()
        self._plan = None

    def _scorer_for(self, point_xy_m: FloatArray) -> OneUAVScorer:
        if self._scorer is None:
            lattice = StepLattice.through(point_xy_m, self.step_m, self.width_m, self.height_m)
            self._scorer = OneUAVScorer(self.context.network, lattice, self.width_m, self.height_m)
        return self._scorer

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        ue = np.array(ue_xy_m, dtype=np.float64)[:, :2]
        if self._snapshots and self._snapshots[-1].shape != ue.shape:
            self._snapshots.clear()  # another UE set: the velocities no longer apply
        self._snapshots.append(ue)
        # reported positions in flight are off any lattice and may be a little outside the
        # area: each UAV plans on the lattice through where it is, inside the area
        uav = self.context.clamp_to_area(np.array(uav_xy_m, dtype=np.float64)[:, :2])
        n_h, n_uav = self.horizon, len(uav)
        n_macro = self.long_horizon // self.coarse_steps
        macro_at = n_h + self.coarse_steps * np.arange(n_macro)
        future = forecast_ues(
            list(self._snapshots),
            n_h + (int(macro_at[-1]) + 1 - n_h if n_macro else 0),
            self.width_m,
            self.height_m,
            self.damping_instants,
        )
        plan = np.repeat(uav[None], n_h, axis=0)  # warm start: the last plan, moved on one
        if self._plan is not None and self._plan.shape[1] == n_uav:
            rest = self._plan[1:]
            if len(rest) and np.allclose(rest[0] - uav, 0.0, atol=self.step_m * 1.01):
                plan[: len(rest)] = rest
                plan[len(rest) :] = rest[-1]
        scorer = self._scorer_for(uav[0])
        for j in [j for _ in range(self.passes) for j in range(n_uav)]:
            lattice = StepLattice.through(uav[j], self.step_m, self.width_m, self.height_m)
            window = _Window(lattice, uav[j], n_h)
            reward = np.full((n_h, window.lattice.n_cells), -math.inf)
            others = np.delete(plan, j, axis=1)
            for h in range(n_h):
                active = window.steps <= h + 1
                reward[h] = self._weights[h] * scorer.score_points(
                    future[h], others[h], window.cells_x, window.cells_y, active
                )
            if n_macro:
                reward[-1] += self._coarse_value(
                    scorer, uav[j], window, future[macro_at], others[-1]
                )
            choice = backward_moves(window.lattice, reward)
            nx = window.lattice.nx
            k, i = divmod(window.start, nx)
            for h in range(n_h):
                dx, dy = LATTICE_MOVES[choice[h, k, i]]
                i, k = i + int(dx), k + int(dy)
                plan[h, j] = window.lattice.xy_of(k * nx + i)
        self._plan = plan
        return plan[0].copy()

    def _coarse_value(
        self,
        scorer: OneUAVScorer,
        uav_xy_m: FloatArray,
        window: _Window,
        future_xy_m: FloatArray,
        others_xy_m: FloatArray,
    ) -> FloatArray:
        """(window cells,) value to go after the fine horizon: DP on the coarse lattice over
        the macro-instants, the others held where their plans end, read at the coarse cell
        nearest each fine cell."""
        c = self.coarse_steps
        coarse = StepLattice.through(uav_xy_m, c * self.step_m, self.width_m, self.height_m)
        xy = coarse.cells_xy_m()
        cx, cy = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
        n_macro = len(future_xy_m)
        reward = np.empty((n_macro, coarse.n_cells))
        for m in range(n_macro):
            instant = self.horizon + c * m
            weight = c * self.discount**instant
            reward[m] = weight * scorer.score_points(future_xy_m[m], others_xy_m, cx, cy)
        to_go = np.empty((n_macro + 1, coarse.ny, coarse.nx))
        backward_moves(coarse, reward, to_go)
        value = to_go[0]  # best total over the macro-instants from each coarse cell
        i = np.clip(np.rint((window.cells_x - coarse.x0_m) / coarse.step_m), 0, coarse.nx - 1)
        k = np.clip(np.rint((window.cells_y - coarse.y0_m) / coarse.step_m), 0, coarse.ny - 1)
        return value[k.astype(np.intp), i.astype(np.intp)]
