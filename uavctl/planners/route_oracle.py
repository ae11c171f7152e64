"""`route-oracle`: the hindsight route optimiser, a reference that knows the whole future walk.

Every UAV's whole route (one position per instant) is solved exactly by dynamic programming over
its step lattice (`uavctl.planners.lattice.StepLattice`: per instant one step of `step_m` in ±x
or ±y, or stay; never more), with the other UAVs' routes held fixed; passes over the UAVs repeat
until a pass gains less than `rel_tol` (at most `max_passes`, default 2). The objective is
what planners decide on: the sum over instants of the mean-channel sum rate (reported numbers
re-score the route with the scenario's fading, like every other planner's).

Per UAV and pass, the DP needs the sum rate of that UAV at every lattice cell it can reach at
every instant, the others in place (`OneUAVScorer`: ~10⁴ cells × 500 UEs per instant, compiled);
the backward recursion V_t(c) = r_t(c) + max over the 5 moves of V_{t+1} is then cheap. A move is
taken only if the exactly re-scored route is better (`sum_rate`), so the result never scores
below its start. The start is the better of staying put and a greedy one-step route (each UAV
in turn takes its best of the five moves at each instant), or routes the caller gives.

The passes are coordinate-wise, so they stop in a local optimum. On the paper walks the one
found from those starts stays with the crowd where it is and arrives late where it gathers
(docs/dqn.md, "References"). So the oracle also starts from
anchored routes (`anchor_every`, default every 100 instants): for an anchor instant a, the UAVs
fly to the grid exhaustive's optimum at a (leaving as late as they can), follow the best route
over the window [a, a + 50) from there, then hold. The passes improve each start separately and
the best result is kept, so anchors can only raise the objective.

It is an oracle: it reads the future, so it is a ceiling for movers, not a flyable planner. The
evaluation harnesses hand it the walk (`uavctl.planners.hindsight`); a flight controller cannot.
Solutions are cached by content (walk, start, network, lattice, settings) in `cache_dir`.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from uavctl.io import atomic_write_json
from uavctl.netmodel.network import Network, sum_rate, sum_rate_batch
from uavctl.planners.base import FloatArray, Planner, PlanningContext, assign_min_travel
from uavctl.planners.hindsight import FutureWalk, NoFutureWalkError
from uavctl.planners.lattice import LATTICE_MOVES, OneUAVScorer, StepLattice
from uavctl.planners.reference_trace import DEFAULT_CACHE_DIR
from uavctl.planners.registry import int_argument, register_planner

SOLVER_VERSION = 2  # 2: anchored starts
# coordinate passes over the UAVs: the second gains ~0.3 % over the first on the paper walks;
# more (route-oracle:P) cost another ~T·cells·UEs each
DEFAULT_PASSES = 2
MAX_PASSES = 20  # the passes stop once one gains < rel_tol; each costs minutes at T = 500
# an anchored start every this many instants (0: none); each costs one more solve
DEFAULT_ANCHOR_EVERY = 100
ANCHOR_WINDOW = 50  # instants the anchored start optimises after its anchor


@dataclass
class RouteSolution:
    """A solved route and how it got there."""

    route_xy_m: FloatArray  # (T, M, 2): position of every UAV at every instant
    objective_bps: float  # mean over instants (and walks) of the mean-channel sum rate
    start_objective_bps: float
    start_name: str
    passes: int
    solve_s: float
    history_bps: list[float] = field(default_factory=list)  # objective after each UAV update


def route_objective(network: Network, walks: Sequence[FloatArray], route_xy_m: FloatArray) -> float:
    """Mean over walks and instants of the exact mean-channel sum rate of a route."""
    total = 0.0
    for walk in walks:
        for t in range(len(route_xy_m)):
            total += sum_rate(network, walk[t], route_xy_m[t])
    return total / (len(walks) * len(route_xy_m))


def max_step_m(initial_xy_m: FloatArray, route_xy_m: FloatArray) -> float:
    """Largest per-instant move of any UAV along a route, metres (Euclidean)."""
    path = np.concatenate([np.asarray(initial_xy_m)[None], np.asarray(route_xy_m)], axis=0)
    return float(np.max(np.linalg.norm(np.diff(path, axis=0), axis=-1), initial=0.0))


def backward_moves(
    lat: StepLattice, reward: FloatArray, to_go: FloatArray | None = None
) -> NDArray[np.int8]:
    """Backward DP over a lattice: the best move (index into LATTICE_MOVES) from every cell at
    every instant, (T, ny, nx), for per-instant rewards (T, ny·nx) (−inf: unreachable); row t
    is the move into instant t (row 0: from the start). `to_go` (T + 1, ny, nx), if given,
    receives the best total from instant t on when at each cell after instant t − 1 (row T: 0)."""
    n_t = len(reward)
    value = reward[n_t - 1].reshape(lat.ny, lat.nx)
    choice = np.empty((n_t, lat.ny, lat.nx), dtype=np.int8)
    shifted = np.empty((len(LATTICE_MOVES), lat.ny, lat.nx))
    if to_go is not None:
        to_go[n_t] = 0.0
    for t in range(n_t - 2, -2, -1):
        shifted.fill(-np.inf)
        for m, (dx, dy) in enumerate(LATTICE_MOVES):
            # shifted[m][k, i] = value[k + dy, i + dx] where that cell exists
            src_k = slice(max(dy, 0), lat.ny + min(dy, 0))
            dst_k = slice(max(-dy, 0), lat.ny + min(-dy, 0))
            src_i = slice(max(dx, 0), lat.nx + min(dx, 0))
            dst_i = slice(max(-dx, 0), lat.nx + min(-dx, 0))
            shifted[m][dst_k, dst_i] = value[src_k, src_i]
        best = np.argmax(shifted, axis=0)  # first maximum: "stay" wins ties
        choice[t + 1] = best  # from a cell at t (or the start, t = −1) to t + 1
        continuation = np.take_along_axis(shifted, best[None], axis=0)[0]
        if to_go is not None:
            to_go[t + 1] = continuation
        if t >= 0:
            value = reward[t].reshape(lat.ny, lat.nx) + continuation
    return choice


class GridOptimumTarget:
    """Where an anchored start flies: the grid exhaustive's optimum for the UEs at its anchor
    (`optimal_positions`: exact, or the best local search where a fleet is too large for it)."""

    def __init__(self, context: PlanningContext) -> None:
        self.network = context.network
        self.n_uavs = context.n_uavs
        grid_size = context.grid_size or 10
        self.candidates_xy_m = context.grid_candidates_xy_m(grid_size)
        self.key = f"grid-optimum:{grid_size}"

    def __call__(self, ue_xy_m: FloatArray) -> FloatArray:
        from uavctl.planners.exhaustive import optimal_positions

        return optimal_positions(self.network, ue_xy_m, self.candidates_xy_m, self.n_uavs)


class RouteOracle:
    """Coordinate-wise exact DP over whole routes (see the module docstring).

    `anchor_every` k > 0 with an `anchor_target`: `solve_cached` also solves from an anchored
    start at instants k, 2k, … (`anchored_route`) and keeps the best.
    """

    def __init__(
        self,
        network: Network,
        width_m: float,
        height_m: float,
        step_m: float,
        max_passes: int = DEFAULT_PASSES,
        rel_tol: float = 1e-5,
        progress: bool = False,
        anchor_every: int = 0,
        anchor_target: GridOptimumTarget | None = None,
        anchor_window: int = ANCHOR_WINDOW,
    ) -> None:
        self.network = network
        self.width_m = float(width_m)
        self.height_m = float(height_m)
        self.step_m = float(step_m)
        self.max_passes = int(max_passes)
        self.rel_tol = float(rel_tol)
        self.progress = progress
        if anchor_every < 0:
            raise ValueError(f"anchor_every must be ≥ 0 instants, got {anchor_every}")
        if anchor_every and anchor_target is None:
            raise ValueError("anchored starts need an anchor_target (where the UAVs fly)")
        if anchor_window < 1:
            raise ValueError(f"anchor_window must be ≥ 1 instant, got {anchor_window}")
        self.anchor_every = int(anchor_every)
        self.anchor_target = anchor_target
        self.anchor_window = int(anchor_window)
        self._scorers: dict[StepLattice, OneUAVScorer] = {}

    def anchors(self, instants: int) -> list[int]:
        """The anchor instants of a T-instant solve: k, 2k, … < T (none without anchors)."""
        if not self.anchor_every:
            return []
        return list(range(self.anchor_every, instants, self.anchor_every))

    def anchored_route(
        self, walks: Sequence[FloatArray], initial_xy_m: FloatArray, anchor: int
    ) -> FloatArray:
        """A start route (T, M, 2) that is in the best place for the window after `anchor`.

        The UAVs are matched to the target's positions (least total travel), each snapped to
        its own lattice, and fly straight there (x, then y), leaving as late as they can to be
        there before `anchor` (a UAV too far away leaves at once and gets as close as it can).
        Over [anchor, anchor + anchor_window) they fly this oracle's best route for that window
        alone, from where they are; then they hold.
        """
        if self.anchor_target is None:
            raise ValueError("anchored starts need an anchor_target")
        initial = np.asarray(initial_xy_m, dtype=np.float64)[:, :2]
        n_t = min(len(w) for w in walks)
        if not 0 < anchor < n_t:
            raise ValueError(f"anchor instant must be in [1, {n_t - 1}], got {anchor}")
        # one route flown on all walks: their summed sum rate is the sum rate of all their UEs
        target = np.asarray(self.anchor_target(np.concatenate([w[anchor] for w in walks])))
        target = target[assign_min_travel(initial, target)]
        route = np.empty((n_t, len(initial), 2))
        for j, start in enumerate(initial):
            lat = self.lattice(start)
            cell = np.rint((target[j] - (lat.x0_m, lat.y0_m)) / lat.step_m)
            cell = np.clip(cell, 0, (lat.nx - 1, lat.ny - 1))  # nearest cell of its lattice
            goal = np.array([lat.x0_m, lat.y0_m]) + lat.step_m * cell
            leave = max(anchor - int(np.abs(goal - start).sum() / lat.step_m + 0.5), 0)
            pos = start.copy()
            for t in range(anchor):
                if t >= leave:
                    axis = 0 if abs(goal[0] - pos[0]) > 1e-6 else 1
                    pos[axis] += lat.step_m * np.sign(goal[axis] - pos[axis])
                route[t, j] = pos
        end = min(anchor + self.anchor_window, n_t)
        # the window by itself, from the default starts (no anchors: `solve` has none of its own)
        solved = self.solve([w[anchor:end] for w in walks], route[anchor - 1])
        route[anchor:end] = solved.route_xy_m
        route[end:] = route[end - 1]
        return route

    def lattice(self, point_xy_m: FloatArray) -> StepLattice:
        return StepLattice.through(point_xy_m, self.step_m, self.width_m, self.height_m)

    def _scorer(self, lattice: StepLattice) -> OneUAVScorer:
        if lattice not in self._scorers:
            self._scorers[lattice] = OneUAVScorer(
                self.network, lattice, self.width_m, self.height_m
            )
        return self._scorers[lattice]

    def greedy_route(self, walk: FloatArray, initial_xy_m: FloatArray) -> FloatArray:
        """Each instant, each UAV in turn takes the best of its five lattice moves (one walk)."""
        lattices = [self.lattice(p) for p in initial_xy_m]
        pos = np.array(initial_xy_m, dtype=np.float64)
        route = np.empty((len(walk), len(pos), 2))
        for t in range(len(walk)):
            for j, lat in enumerate(lattices):
                trial = np.repeat(pos[None], len(LATTICE_MOVES), axis=0)
                trial[:, j] = pos[j] + LATTICE_MOVES * self.step_m
                inside = (
                    (trial[:, j, 0] >= lat.x0_m - 1e-6)
                    & (trial[:, j, 0] <= lat.x0_m + (lat.nx - 1) * lat.step_m + 1e-6)
                    & (trial[:, j, 1] >= lat.y0_m - 1e-6)
                    & (trial[:, j, 1] <= lat.y0_m + (lat.ny - 1) * lat.step_m + 1e-6)
                )
                values = np.where(inside, sum_rate_batch(self.network, walk[t], trial), -np.inf)
                pos = trial[int(np.argmax(values))]
            route[t] = pos
        return route

    def _rewards(
        self, walks: Sequence[FloatArray], route: FloatArray, initial_xy_m: FloatArray, j: int
    ) -> tuple[StepLattice, int, FloatArray]:
        """UAV j's lattice, start cell and (T, cells) sum rates with the others' routes held
        (−inf where a cell cannot be reached by instant t)."""
        lat = self.lattice(initial_xy_m[j])
        scorer = self._scorer(lat)
        start = lat.index_of(initial_xy_m[j])
        steps = lat.manhattan_from(start)
        n_t = len(route)
        others = np.delete(route, j, axis=1)  # (T, M−1, 2)
        reward = np.empty((n_t, lat.n_cells))
        for t in range(n_t):
            active = steps <= t + 1
            reward[t] = 0.0
            for walk in walks:
                reward[t] += scorer.score_cells(walk[t], others[t], active)
        return lat, start, reward

    @staticmethod
    def _backward(
        lat: StepLattice, reward: FloatArray, to_go: FloatArray | None = None
    ) -> NDArray[np.int8]:
        return backward_moves(lat, reward, to_go)

    def _dp_one(
        self, walks: Sequence[FloatArray], route: FloatArray, initial_xy_m: FloatArray, j: int
    ) -> FloatArray:
        """UAV j's best route (T, 2) over its lattice with the others' routes held."""
        lat, start, reward = self._rewards(walks, route, initial_xy_m, j)
        choice = self._backward(lat, reward)
        n_t = len(route)
        out = np.empty((n_t, 2))
        k, i = divmod(start, lat.nx)
        for t in range(n_t):
            dx, dy = LATTICE_MOVES[choice[t, k, i]]
            i, k = i + int(dx), k + int(dy)
            out[t] = lat.xy_of(k * lat.nx + i)
        return out

    def value_to_go(
        self, walks: Sequence[FloatArray], route: FloatArray, initial_xy_m: FloatArray, j: int
    ) -> tuple[StepLattice, FloatArray]:
        """UAV j's value to go on its lattice with the others on `route`: (T + 1, ny, nx), entry
        [t, k, i] = the best mean-channel sum rate summed over instants t.. when UAV j is at
        cell (k, i) before instant t's move (−inf where unreachable; row T: 0)."""
        lat, _, reward = self._rewards(walks, route, initial_xy_m, j)
        to_go = np.empty((len(route) + 1, lat.ny, lat.nx))
        self._backward(lat, reward, to_go)
        return lat, to_go

    def solve(
        self,
        walks: Sequence[FloatArray],
        initial_xy_m: FloatArray,
        starts: dict[str, FloatArray] | None = None,
        on_pass: Callable[[RouteSolution], None] | None = None,
        resume: RouteSolution | None = None,
        anchor: int | None = None,
    ) -> RouteSolution:
        """Best routes for the walks (one route flown on all of them: the objective is their
        mean), from `initial_xy_m` (M, 2) on the step lattice. `on_pass` sees the solution
        after every pass but the last (exactly what a run with fewer passes returns); `resume`
        continues such a solution (same result as solving from the start). `anchor` a: start
        from `anchored_route(…, a)` alone (not the better of it and the default starts: each
        start gets its own passes, `solve_cached` keeps the best)."""
        t0 = time.perf_counter()
        walks = [np.asarray(w, dtype=np.float64) for w in walks]
        initial = np.asarray(initial_xy_m, dtype=np.float64)[:, :2]
        n_t = min(len(w) for w in walks)
        walks = [w[:n_t] for w in walks]
        for p in initial:  # fail early, with the reason, if a start is off its own lattice
            self.lattice(p).index_of(p)
        first_pass = 1
        if resume is not None and not starts:
            route = np.array(resume.route_xy_m, dtype=np.float64)
            current, start_value = resume.objective_bps, resume.start_objective_bps
            start_name, history = resume.start_name, list(resume.history_bps)
            first_pass = resume.passes + 1
            t0 -= resume.solve_s
        else:
            if anchor is not None:
                candidates = {f"anchor@{anchor}": self.anchored_route(walks, initial, anchor)}
            else:
                candidates = {"stay": np.repeat(initial[None], n_t, axis=0)}
                candidates["greedy-step"] = self.greedy_route(walks[0], initial)
            candidates.update(starts or {})
            scored = {
                name: route_objective(self.network, walks, np.asarray(r))
                for name, r in candidates.items()
            }
            start_name = max(scored, key=lambda k: scored[k])
            route = np.array(candidates[start_name], dtype=np.float64)
            current = start_value = scored[start_name]
            history = [current]
        passes = first_pass - 1
        n_uav = len(initial)
        if first_pass > 1 and len(history) > n_uav:  # did the resumed run's last pass converge?
            before = history[-1 - n_uav]
            if current - before <= self.rel_tol * before:
                first_pass = self.max_passes + 1  # a fresh run would have stopped there too
        for passes in range(first_pass, self.max_passes + 1):
            before = current
            for j in range(len(initial)):
                trial = route.copy()
                trial[:, j] = self._dp_one(walks, route, initial, j)
                value = route_objective(self.network, walks, trial)
                if value > current * (1.0 + 1e-12):
                    route, current = trial, value
                history.append(current)
                if self.progress:
                    print(
                        f"route-oracle [{start_name}] pass {passes} UAV {j}: "
                        f"{current / 1e6:.3f} Mbit/s "
                        f"({time.perf_counter() - t0:.0f} s)",
                        file=sys.stderr,
                        flush=True,
                    )
            if current - before <= self.rel_tol * before:
                break
            if on_pass is not None and passes < self.max_passes:
                on_pass(
                    RouteSolution(
                        route.copy(),
                        current,
                        start_value,
                        start_name,
                        passes,
                        time.perf_counter() - t0,
                        list(history),
                    )
                )
        return RouteSolution(
            route, current, start_value, start_name, passes, time.perf_counter() - t0, history
        )


def _cache_key(
    network: Network,
    walks: Sequence[FloatArray],
    initial: FloatArray,
    oracle: RouteOracle,
    max_passes: int | None = None,
    anchor: int | None = None,
) -> str:
    passes = oracle.max_passes if max_passes is None else max_passes
    h = hashlib.sha256()
    h.update(f"v{SOLVER_VERSION};{oracle.step_m};{oracle.width_m};{oracle.height_m};".encode())
    h.update(f"{passes};{oracle.rel_tol};{network!r}".encode())
    if anchor is not None:  # one start of a multi-start solve (the default start has none)
        assert oracle.anchor_target is not None
        h.update(f";anchor={anchor};{oracle.anchor_window};{oracle.anchor_target.key}".encode())
    h.update(np.ascontiguousarray(initial, dtype=np.float64).tobytes())
    for w in walks:
        h.update(np.ascontiguousarray(w, dtype=np.float64).tobytes())
    return h.hexdigest()


def _write_solution(path: Path, key: str, sol: RouteSolution) -> None:
    atomic_write_json(
        path,
        {
            "key": key,
            "route_xy_m": sol.route_xy_m.tolist(),
            "objective_bps": sol.objective_bps,
            "start_objective_bps": sol.start_objective_bps,
            "start_name": sol.start_name,
            "passes": sol.passes,
            "solve_s": sol.solve_s,
            "history_bps": sol.history_bps,
        },
    )


def _read_solution(key: str, path: Path) -> RouteSolution | None:
    """A solution `_write_solution` kept under `key`, or None (no file, or another key's)."""
    if not path.is_file():
        return None
    doc = json.loads(path.read_text())
    if doc.get("key") != key:
        return None
    return RouteSolution(
        np.asarray(doc["route_xy_m"], dtype=np.float64),
        doc["objective_bps"], doc["start_objective_bps"], doc["start_name"],
        doc["passes"], doc["solve_s"], doc["history_bps"],
    )  # fmt: skip


def solve_cached(
    oracle: RouteOracle,
    walks: Sequence[FloatArray],
    initial_xy_m: FloatArray,
    cache_dir: str | Path | None,
) -> RouteSolution:
    """The oracle's best route: from the default start and from every anchored start
    (`RouteOracle.anchors`), each solved (or read from `cache_dir`) on its own; the one with
    the highest objective is kept, with `solve_s` the time of all of them."""
    initial = np.asarray(initial_xy_m, dtype=np.float64)[:, :2]
    n_t = min(len(w) for w in walks)
    walks = [np.asarray(w, dtype=np.float64)[:n_t] for w in walks]
    best = _solve_one_cached(oracle, walks, initial, cache_dir, None)
    total_s = best.solve_s
    for anchor in oracle.anchors(n_t):
        sol = _solve_one_cached(oracle, walks, initial, cache_dir, anchor)
        total_s += sol.solve_s
        if sol.objective_bps > best.objective_bps:
            best = sol
    return RouteSolution(
        best.route_xy_m, best.objective_bps, best.start_objective_bps, best.start_name,
        best.passes, total_s, best.history_bps,
    )  # fmt: skip


def _solve_one_cached(
    oracle: RouteOracle,
    walks: list[FloatArray],
    initial: FloatArray,
    cache_dir: str | Path | None,
    anchor: int | None,
) -> RouteSolution:
    """`oracle.solve` from one start, kept in `cache_dir` keyed by the content of everything
    it depends on.

    The solution after each earlier pass p is kept too, under the key of a p-pass solve (it is
    exactly what that solve returns: same start, same updates in the same order).
    """
    if cache_dir is None:
        return oracle.solve(walks, initial, anchor=anchor)
    folder = Path(cache_dir)

    def where(passes: int) -> tuple[str, Path]:
        key = _cache_key(oracle.network, walks, initial, oracle, passes, anchor)
        return key, folder / f"route_oracle_{key[:24]}.json"

    key, path = where(oracle.max_passes)
    done = _read_solution(key, path)
    if done is not None:
        return done

    def keep(sol: RouteSolution) -> None:
        earlier_key, earlier_path = where(sol.passes)
        _write_solution(earlier_path, earlier_key, sol)

    # the furthest earlier pass already solved (and not converged) is continued, not redone
    resume = None
    for p in range(oracle.max_passes - 1, 0, -1):
        earlier = _read_solution(*where(p))
        if earlier is not None and earlier.passes == p:
            resume = earlier
            break
    sol = oracle.solve(walks, initial, on_pass=keep, resume=resume, anchor=anchor)
    _write_solution(path, key, sol)
    return sol


def oracle_for(
    context: PlanningContext,
    max_passes: int = DEFAULT_PASSES,
    anchor_every: int = DEFAULT_ANCHOR_EVERY,
    progress: bool = False,
) -> RouteOracle:
    """The oracle the reference planners use, with anchored starts at the grid optimum."""
    return RouteOracle(
        context.network, context.area_width_m, context.area_height_m, context.step_m,
        max_passes=max_passes, progress=progress, anchor_every=anchor_every,
        anchor_target=GridOptimumTarget(context) if anchor_every else None,
    )  # fmt: skip


def parse_oracle_settings(text: str, spec: str) -> tuple[int, int]:
    """`P` or `P,K` (passes, anchored start every K instants; K = 0: none) → (P, K); empty:
    the defaults; a ValueError naming the spec otherwise."""
    if not text:
        return DEFAULT_PASSES, DEFAULT_ANCHOR_EVERY
    passes_text, sep, every_text = text.partition(",")
    passes = int_argument(passes_text, 1, MAX_PASSES)
    if passes is None:
        raise ValueError(
            f"{spec}: passes must be an integer in 1 … {MAX_PASSES}, e.g. …:2 or …:2,100"
        )
    every = int_argument(every_text, 0) if sep else DEFAULT_ANCHOR_EVERY
    if every is None:
        raise ValueError(
            f"{spec}: the anchor period must be an integer ≥ 0 instants (0: no anchored "
            "starts), e.g. …:2,100"
        )
    return passes, every


def _from_spec(context: PlanningContext, scenario: object, argument: str | None) -> Planner:
    from uavctl.planners.references import make_reference_planner

    spec = "route-oracle" + ("" if argument is None else f":{argument}")
    return make_reference_planner(spec, context, scenario)  # type: ignore[arg-type,return-value]


@register_planner(
    "route-oracle",
    "hindsight reference: every UAV's whole route by exact DP on the step lattice, P passes, "
    "anchored starts every K instants (knows the evaluated walk; not flyable)",
    argument="P[,K]",
    factory=_from_spec,
)
class RouteOraclePlanner(Planner):
    """`route-oracle`: flies the route solved on the evaluated walk itself (hindsight)."""

    name = "route-oracle"
    uses_future_walk = True

    def __init__(
        self,
        context: PlanningContext,
        max_passes: int = DEFAULT_PASSES,
        cache_dir: str | Path | None = DEFAULT_CACHE_DIR,
        progress: bool = False,
        anchor_every: int = DEFAULT_ANCHOR_EVERY,
    ) -> None:
        super().__init__(context)
        self.oracle = oracle_for(context, max_passes, anchor_every, progress)
        self.cache_dir = cache_dir
        self._initial: FloatArray | None = None
        self._route: FloatArray | None = None
        self.solution: RouteSolution | None = None
        self.extra_metrics: dict[str, float] = {}

    def reset(self, initial_uav_xy_m: FloatArray) -> None:
        self._initial = np.array(initial_uav_xy_m, dtype=np.float64)[:, :2]
        self._route = None

    def prepare(self, walk: FutureWalk) -> None:
        if self._initial is None:
            raise RuntimeError("route-oracle: reset(initial positions) before prepare(walk)")
        self.solution = solve_cached(self.oracle, [walk.ue_xy_m], self._initial, self.cache_dir)
        self._route = self.solution.route_xy_m
        self.extra_metrics = {
            "oracle_objective_mean_channel_bps": self.solution.objective_bps,
            "oracle_start_objective_mean_channel_bps": self.solution.start_objective_bps,
            "oracle_passes": float(self.solution.passes),
            "oracle_solve_s": self.solution.solve_s,
        }

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        if self._route is None:
            raise NoFutureWalkError(
                "route-oracle knows the future walk: it runs only where the evaluation hands it "
                "the walk (uavctl eval / replay / reproduce, uavctl.train.evaluate), not in flight"
            )
        return self._route[min(instant, len(self._route) - 1)].copy()
