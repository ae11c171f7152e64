"""UE mobility: the paper's random walk, with drift toward a target region for scheduled moves.

The exact rule, per instant t and per UE (all UEs move together as arrays):

1. The UE's group has legs `(until_fraction, target)`; the active leg is the first whose
   `until_fraction · T` is greater than t (the last leg stays active after the window).
2. A move is one of left, right, forward (+y), backward (−y) or stay, of length `step_m`.
3. `target = "free"`: the move is drawn uniformly from the five (probability 1/5 each).
4. `target = region` (a rectangle): each UE has a fixed goal point drawn uniformly inside the
   region. While the UE is outside the region it drifts: with probability `drift_probability` it
   takes the move that reduces the larger of its |Δx|, |Δy| to the goal, otherwise a uniform move
   of the five. Once inside, it walks uniformly and is confined to the region.
5. `target = "home"`: the same drift toward the UE's initial position until it is within one
   step of it, then a uniform walk over the whole area.
6. Edges reflect: a move that would leave the UE's confinement (the region once inside it, else
   the area) is reversed, so the UE steps the other way.

Initial positions are uniform over the group's start region, fixed by the scenario's
`ue_init` seed; the walk noise comes from its own generator (the `walk` seed, or one per episode).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# the five moves of the paper: (dx, dy) in steps
MOVES = np.array([[-1, 0], [1, 0], [0, 1], [0, -1], [0, 0]], dtype=np.float64)
MOVE_NAMES = ("left", "right", "forward", "backward", "stay")
STAY = int(np.flatnonzero((MOVES == 0).all(axis=1))[0])  # the row of MOVES that stays


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle [x_min, x_max] × [y_min, y_max], metres."""

    x_min_m: float
    y_min_m: float
    x_max_m: float
    y_max_m: float

    def contains(self, xy: FloatArray) -> NDArray[np.bool_]:
        return (
            (xy[..., 0] >= self.x_min_m)
            & (xy[..., 0] <= self.x_max_m)
            & (xy[..., 1] >= self.y_min_m)
            & (xy[..., 1] <= self.y_max_m)
        )

    def sample(self, rng: np.random.Generator, n: int) -> FloatArray:
        x = rng.uniform(self.x_min_m, self.x_max_m, n)
        y = rng.uniform(self.y_min_m, self.y_max_m, n)
        return np.stack([x, y], axis=-1)

    @property
    def lows(self) -> FloatArray:
        return np.array([self.x_min_m, self.y_min_m])

    @property
    def highs(self) -> FloatArray:
        return np.array([self.x_max_m, self.y_max_m])


Target = Rect | Literal["free", "home"]


@dataclass(frozen=True)
class Leg:
    until_fraction: float
    target: Target


@dataclass(frozen=True)
class UEGroup:
    """UEs that share a start region and a schedule of legs."""

    name: str
    count: int
    start: Rect
    legs: tuple[Leg, ...]
    drift_probability: float = 0.9


class RandomWalkMobility:
    """All UEs of a scenario; `trajectory()` gives their positions at every instant."""

    def __init__(
        self,
        area: Rect,
        groups: tuple[UEGroup, ...],
        step_m: float,
        instants: int,
        schedule_instants: int | None = None,
    ) -> None:
        """`instants`: trajectory length; `schedule_instants`: the T the legs' fractions refer to.

        A horizon shorter than the scenario's T is the first instants of the same schedule, not
        a compressed one (UEs walk at their own speed).
        """
        self.area = area
        self.groups = groups
        self.step_m = float(step_m)
        self.instants = int(instants)
        self.schedule_instants = int(schedule_instants or instants)
        self.n_ues = sum(g.count for g in groups)

    def initial_positions(self, seed: int) -> FloatArray:
        """(U, 2) start positions, fixed by the seed; goal points are drawn after them."""
        rng = np.random.default_rng([seed, 0x1417])
        return np.concatenate([g.start.sample(rng, g.count) for g in self.groups], axis=0)

    def _goal_points(self, seed: int) -> list[dict[int, FloatArray]]:
        rng = np.random.default_rng([seed, 0x90A1])
        goals: list[dict[int, FloatArray]] = []
        for g in self.groups:
            per_leg: dict[int, FloatArray] = {}
            for k, leg in enumerate(g.legs):
                if isinstance(leg.target, Rect):
                    per_leg[k] = leg.target.sample(rng, g.count)
            goals.append(per_leg)
        return goals

    def trajectory(self, init_seed: int, walk_rng: np.random.Generator) -> FloatArray:
        """(T, U, 2) positions at instants 0..T−1; instant 0 is the initial snapshot.

        With numba the walk runs as one compiled loop over instants and UEs
        (`_walk_kernel`) on the same draws, taken from `walk_rng` in the same order as the
        per-instant reference `_step`: the trajectory and the generator's state after it are
        bit-identical either way (tests/test_mobility.py compares them).
        """
        if _walk_kernel is None or not FAST_WALK:
            return self.trajectory_reference(init_seed, walk_rng)
        pos = self.initial_positions(init_seed)
        goals = self._goal_points(init_seed)
        n, n_t = self.n_ues, self.instants
        # the draws of every instant, in `_step`'s order: n move indices, then n uniforms
        moves = np.empty((max(n_t - 1, 0), n), dtype=np.int64)
        draws = np.empty((max(n_t - 1, 0), n))
        for t in range(n_t - 1):
            moves[t] = walk_rng.integers(0, 5, n)
            walk_rng.random(n, out=draws[t])
        n_groups = len(self.groups)
        n_legs = max(len(g.legs) for g in self.groups) if self.groups else 1
        group_of = np.empty(n, dtype=np.int64)
        kind = np.zeros((n_groups, n_legs), dtype=np.int64)  # 0 free, 1 region, 2 home
        rect = np.zeros((n_groups, n_legs, 4))
        goal = np.zeros((n_legs, n, 2))
        drift_p = np.empty(n_groups)
        leg_at = np.empty((max(n_t, 1), n_groups), dtype=np.int64)
        start = 0
        for g_idx, group in enumerate(self.groups):
            group_of[start : start + group.count] = g_idx
            drift_p[g_idx] = group.drift_probability
            for k, leg in enumerate(group.legs):
                if isinstance(leg.target, Rect):
                    kind[g_idx, k] = 1
                    r = leg.target
                    rect[g_idx, k] = (r.x_min_m, r.y_min_m, r.x_max_m, r.y_max_m)
                    goal[k, start : start + group.count] = goals[g_idx][k]
                elif leg.target == "home":
                    kind[g_idx, k] = 2
            for t in range(n_t):
                leg_at[t, g_idx] = self._active_leg(group, t)
            start += group.count
        out = np.empty((n_t, n, 2))
        if n_t:
            out[0] = pos
        a = self.area
        area = np.array([a.x_min_m, a.y_min_m, a.x_max_m, a.y_max_m])
        _walk_kernel(
            out, moves, draws, group_of, leg_at, kind, rect, goal, drift_p, area, self.step_m, MOVES
        )
        return out

    def trajectory_reference(self, init_seed: int, walk_rng: np.random.Generator) -> FloatArray:
        """`trajectory` one instant at a time in numpy (`_step`): the reference, and the path
        without numba."""
        pos = self.initial_positions(init_seed)
        home = pos.copy()
        goals = self._goal_points(init_seed)
        out = np.empty((self.instants, self.n_ues, 2))
        out[0] = pos
        for t in range(1, self.instants):
            pos = self._step(pos, home, goals, t, walk_rng)
            out[t] = pos
        return out

    def _active_leg(self, group: UEGroup, t: int) -> int:
        for k, leg in enumerate(group.legs):
            if t < leg.until_fraction * self.schedule_instants:
                return k
        return len(group.legs) - 1

    def _step(
        self,
        pos: FloatArray,
        home: FloatArray,
        goals: list[dict[int, FloatArray]],
        t: int,
        rng: np.random.Generator,
    ) -> FloatArray:
        n = len(pos)
        # one draw set per instant for every UE, whatever its group: reproducible and cheap
        uniform_move = MOVES[rng.integers(0, 5, n)]
        drift_draw = rng.random(n)
        new = pos.copy()
        start = 0
        for g_idx, group in enumerate(self.groups):
            sl = slice(start, start + group.count)
            start += group.count
            k = self._active_leg(group, t)
            target = group.legs[k].target
            p = pos[sl]
            move = uniform_move[sl].copy()
            lows = np.broadcast_to(self.area.lows, p.shape).copy()
            highs = np.broadcast_to(self.area.highs, p.shape).copy()
            if target != "free":
                if isinstance(target, Rect):
                    goal = goals[g_idx][k]
                    arrived = target.contains(p)
                    lows[arrived] = target.lows
                    highs[arrived] = target.highs
                else:  # home
                    goal = home[sl]
                    arrived = np.max(np.abs(goal - p), axis=1) < self.step_m
                delta = goal - p
                use_x = np.abs(delta[:, 0]) >= np.abs(delta[:, 1])
                drift = np.zeros_like(p)
                drift[use_x, 0] = np.sign(delta[use_x, 0])
                drift[~use_x, 1] = np.sign(delta[~use_x, 1])
                drifting = (~arrived) & (drift_draw[sl] < group.drift_probability)
                move[drifting] = drift[drifting]
            cand = p + move * self.step_m
            outside = np.any((cand < lows) | (cand > highs), axis=1)
            cand[outside] = p[outside] - move[outside] * self.step_m
            # a step larger than the confinement leaves the UE where it was
            still_out = np.any((cand < lows) | (cand > highs), axis=1)
            cand[still_out] = p[still_out]
            new[sl] = cand
        return new


# --- the compiled walk (numba, optional) ---------------------------------------------------------
# FAST_WALK = False forces the numpy reference path (tests compare the two).
FAST_WALK = True

try:
    from uavctl.netmodel._kernels import HAVE_NUMBA
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

if HAVE_NUMBA:
    from numba import njit

    @njit(cache=True)
    def _walk_kernel(out, moves, draws, group_of, leg_at, kind, rect, goal, drift_p, area, step_m,
                     move_table):  # fmt: skip
        """`_step` for every instant t ≥ 1 and UE, element by element: the same float
        operations in the same order (no fastmath, no contraction), so bit-identical."""
        n_t, n = out.shape[0], out.shape[1]
        for t in range(1, n_t):
            for u in range(n):
                px = out[t - 1, u, 0]
                py = out[t - 1, u, 1]
                g = group_of[u]
                k = leg_at[t, g]
                mx = move_table[moves[t - 1, u], 0]
                my = move_table[moves[t - 1, u], 1]
                lo_x, lo_y, hi_x, hi_y = area[0], area[1], area[2], area[3]
                what = kind[g, k]
                if what != 0:
                    if what == 1:
                        gx = goal[k, u, 0]
                        gy = goal[k, u, 1]
                        r = rect[g, k]
                        arrived = px >= r[0] and px <= r[2] and py >= r[1] and py <= r[3]
                        if arrived:
                            lo_x, lo_y, hi_x, hi_y = r[0], r[1], r[2], r[3]
                    else:
                        gx = out[0, u, 0]
                        gy = out[0, u, 1]
                        arrived = max(abs(gx - px), abs(gy - py)) < step_m
                    dx = gx - px
                    dy = gy - py
                    if not arrived and draws[t - 1, u] < drift_p[g]:
                        if abs(dx) >= abs(dy):
                            mx = np.sign(dx)
                            my = 0.0
                        else:
                            mx = 0.0
                            my = np.sign(dy)
                cx = px + mx * step_m
                cy = py + my * step_m
                if cx < lo_x or cx > hi_x or cy < lo_y or cy > hi_y:
                    cx = px - mx * step_m
                    cy = py - my * step_m
                    # a step larger than the confinement leaves the UE where it was
                    if cx < lo_x or cx > hi_x or cy < lo_y or cy > hi_y:
                        cx = px
                        cy = py
                out[t, u, 0] = cx
                out[t, u, 1] = cy

else:  # pragma: no cover - without numba `trajectory` runs the numpy reference
    _walk_kernel = None  # type: ignore[assignment]


def share_inside(positions: FloatArray, region: Rect) -> float:
    """Fraction of UEs inside a region (for checks and plots)."""
    return float(np.mean(region.contains(positions)))


def section_one(width_m: float, height_m: float) -> Rect:
    """The paper's Section 1: 0 < x ≤ W/2, 0 < y ≤ H/2."""
    return Rect(0.0, 0.0, width_m / 2.0, height_m / 2.0)


MobilityTargetName = Literal["free", "home"]
__all__ = [
    "MOVES",
    "MOVE_NAMES",
    "Leg",
    "RandomWalkMobility",
    "Rect",
    "UEGroup",
    "section_one",
    "share_inside",
]
