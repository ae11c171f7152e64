"""The step lattice and the sum rate of one UAV placed at every lattice cell, the others held.

A UAV that moves one step of `step_m` in ±x/±y (or stays) per instant lives on a lattice: its
start plus integer multiples of the step, inside the area. `StepLattice` is that set of cells.

`OneUAVScorer` answers "what is the mean-channel sum rate if UAV j sits at cell c, for every
cell c, with every other UAV and GBS where it is", the inner question of both the route oracle
(one UAV's whole route by dynamic programming, `uavctl.planners.route_oracle`) and the
lattice-refined exhaustive (`LatticeRefinedPlanner`, coordinate descent at one instant). With the
others fixed, each UE's state reduces to four numbers (noise-normalised): the power S of its
current server, the interference A it would see if the new UAV served it, the interference B it
sees from its current server's competitors, and W = 1 if the new UAV would interfere with its
current server. A cell c at horizontal distance d (eligible if PL(d) ≤ PL_max, i.e. d ≤ the
coverage radius: path loss grows with d) and power r then gives

    served by c (eligible and d < D, the current server's distance): log2(1 + r / (1 + A)),
    otherwise:                                                        log2(1 + S / (1 + B + W·r)),

which reproduces `uavctl.netmodel.network.evaluate` (ties stay with the GBS / earlier UAV). r(d)
comes from a table of the exact A2G path loss at 0.25 m spacing, linearly interpolated (relative
error < 1e-6); callers re-score their answer exactly with `sum_rate` before they accept it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from uavctl.netmodel import _kernels
from uavctl.netmodel._xp import NUMPY
from uavctl.netmodel.channel import a2g_path_loss_db, dbm_to_mw
from uavctl.netmodel.links import ground_tables, uav_links
from uavctl.netmodel.network import Network, sum_rate
from uavctl.planners.base import FloatArray, Planner, PlanningContext
from uavctl.planners.registry import register_planner

IntArray = NDArray[np.intp]
TABLE_SPACING_M = 0.25
BLOCK = 8  # UEs per log in the compiled kernel (a power of two)
# 4-neighbourhood plus stay: (dx, dy) in steps, "stay" first so that ties keep the UAV in place
LATTICE_MOVES = np.array([[0, 0], [-1, 0], [1, 0], [0, 1], [0, -1]], dtype=np.intp)


@dataclass(frozen=True)
class StepLattice:
    """Cells origin + (i, k)·step inside [0, W] × [0, H]; flat index = k·nx + i (row-major)."""

    x0_m: float  # x of column 0
    y0_m: float  # y of row 0
    step_m: float
    nx: int
    ny: int

    @classmethod
    def through(cls, point_xy_m: FloatArray, step_m: float, width_m: float, height_m: float):
        """The lattice of a UAV at `point_xy_m` (it can reach exactly these cells)."""
        px, py = float(point_xy_m[0]), float(point_xy_m[1])
        if step_m <= 0:
            raise ValueError(f"step must be > 0, got {step_m}")
        eps = 1e-9 * max(width_m, height_m, 1.0)
        i_lo = math.floor(px / step_m + eps / step_m)
        k_lo = math.floor(py / step_m + eps / step_m)
        x0 = px - i_lo * step_m
        y0 = py - k_lo * step_m
        nx = math.floor((width_m - x0) / step_m + eps / step_m) + 1
        ny = math.floor((height_m - y0) / step_m + eps / step_m) + 1
        return cls(x0, y0, float(step_m), nx, ny)

    @property
    def n_cells(self) -> int:
        return self.nx * self.ny

    def cells_xy_m(self) -> FloatArray:
        xs = self.x0_m + self.step_m * np.arange(self.nx)
        ys = self.y0_m + self.step_m * np.arange(self.ny)
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        return np.stack([gx.ravel(), gy.ravel()], axis=-1)

    def index_of(self, xy_m: FloatArray) -> int:
        """Flat index of a point on the lattice; ValueError if it is off the lattice."""
        i = (float(xy_m[0]) - self.x0_m) / self.step_m
        k = (float(xy_m[1]) - self.y0_m) / self.step_m
        ii, kk = round(i), round(k)
        if (
            abs(i - ii) > 1e-6
            or abs(k - kk) > 1e-6
            or not (0 <= ii < self.nx and 0 <= kk < self.ny)
        ):
            raise ValueError(f"point {list(map(float, xy_m))} is not on the lattice {self}")
        return kk * self.nx + ii

    def xy_of(self, index: int | IntArray) -> FloatArray:
        idx = np.asarray(index, dtype=np.intp)
        return np.stack(
            [self.x0_m + self.step_m * (idx % self.nx), self.y0_m + self.step_m * (idx // self.nx)],
            axis=-1,
        ).astype(np.float64)

    def manhattan_from(self, index: int) -> IntArray:
        """(ny·nx,) steps from cell `index` to every cell (moves are ±x/±y, one per instant)."""
        i0, k0 = index % self.nx, index // self.nx
        ii = np.abs(np.arange(self.nx) - i0)
        kk = np.abs(np.arange(self.ny) - k0)
        return (kk[:, None] + ii[None, :]).ravel()


def coverage_radius_m(network: Network) -> float:
    """Largest horizontal distance with mean A2G path loss ≤ PL_max (path loss grows with it)."""
    radio = network.radio
    h = network.uav_height_m

    def pl(d: float) -> float:
        return float(a2g_path_loss_db(h, d, radio.a2g, radio.carrier_hz))

    if pl(0.0) > radio.pl_max_db:
        return -1.0  # no UE is ever eligible
    lo, hi = 0.0, 1.0
    while pl(hi) <= radio.pl_max_db:
        lo, hi = hi, hi * 2.0
        if hi > 1e8:
            return math.inf
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if pl(mid) <= radio.pl_max_db:
            lo = mid
        else:
            hi = mid
    return lo


class RxTable:
    """Received UAV power / noise as a function of horizontal distance (table, linear interp)."""

    def __init__(self, network: Network, max_distance_m: float) -> None:
        radio = network.radio
        n = math.ceil(max_distance_m / TABLE_SPACING_M) + 3
        d = np.arange(n) * TABLE_SPACING_M
        pl_db = a2g_path_loss_db(network.uav_height_m, d, radio.a2g, radio.carrier_hz)
        self.values = dbm_to_mw(radio.uav_tx_dbm - pl_db) / radio.noise_mw
        self.inv_spacing = 1.0 / TABLE_SPACING_M
        self.coverage_m = coverage_radius_m(network)


def ue_state(
    network: Network, ue_xy_m: FloatArray, others_xy_m: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Per UE (D, S, A, B, W) with the other UAVs `others_xy_m` (K, 2) and the GBSs in place."""
    radio = network.radio
    noise = radio.noise_mw
    ue = np.asarray(ue_xy_m, dtype=np.float64).reshape(-1, 2)
    n_ue = len(ue)
    gbs_dist, gbs_rx = ground_tables(network, ue)
    gbs_rx = gbs_rx / noise
    if len(others_xy_m):
        others = np.asarray(others_xy_m, dtype=np.float64)
        heights = np.full(len(others), network.uav_height_m)
        dist, rx, ok = uav_links(radio, ue, others, heights, NUMPY)
        rx = rx / noise
        eff = np.where(ok, dist, np.inf)
    else:
        rx = np.zeros((n_ue, 0))
        eff = np.zeros((n_ue, 0))
    all_d = np.concatenate([gbs_dist, eff], axis=1)  # GBSs first: ties go to them
    all_rx = np.concatenate([gbs_rx, rx], axis=1)
    n_gbs = gbs_dist.shape[1]
    if all_d.shape[1]:
        pick = np.argmin(all_d, axis=1)
        D = all_d[np.arange(n_ue), pick]
        S = all_rx[np.arange(n_ue), pick]
    else:
        pick = np.zeros(n_ue, dtype=np.intp)
        D = np.full(n_ue, np.inf)
        S = np.zeros(n_ue)
    unserved = ~np.isfinite(D)
    S = np.where(unserved, 0.0, S)
    uav_total = rx.sum(axis=1)
    gbs_total = gbs_rx.sum(axis=1)
    if radio.spectrum == "shared":
        A = uav_total + gbs_total
        B = np.maximum(A - S, 0.0)
        W = np.ones(n_ue)
    else:  # split: UAVs and GBSs on separate bands
        A = uav_total
        by_uav = pick >= n_gbs
        B = np.maximum(np.where(by_uav, uav_total, gbs_total) - S, 0.0)
        W = np.where(by_uav | unserved, 1.0, 0.0)
    return D, S, A, B, W


if _kernels.HAVE_NUMBA:
    from numba import njit, prange

    @njit(cache=True, parallel=True, fastmath={"reassoc", "contract", "arcp", "nsz", "afn"})
    def _cell_bits_numba(cells_x, cells_y, active, ue_x, ue_y, D, S, A, B, W, table, inv_sp, cov):
        # fast-math without nnan/ninf: D may be inf (no server yet) and must compare as such.
        # Σ_u ln(num_u / den_u) as one log per block of BLOCK UEs (products, no per-UE log or
        # division); every factor is ≥ 1 and ≤ `factor_bound`, checked by the caller
        n_c = len(cells_x)
        n_u = len(ue_x)
        out = np.full(n_c, -np.inf)
        n_tab = len(table) - 1
        for c in prange(n_c):
            if not active[c]:
                continue
            cx = cells_x[c]
            cy = cells_y[c]
            acc = 0.0
            num = 1.0
            den = 1.0
            for u in range(n_u):
                dx = ue_x[u] - cx
                dy = ue_y[u] - cy
                d = math.sqrt(dx * dx + dy * dy)
                f = d * inv_sp
                i = int(f)
                if i >= n_tab:
                    i = n_tab - 1
                w = f - i
                r = table[i] + w * (table[i + 1] - table[i])
                if d <= cov and d < D[u]:
                    q = 1.0 + A[u]
                    num *= q + r
                    den *= q
                else:
                    q = 1.0 + B[u] + W[u] * r
                    num *= q + S[u]
                    den *= q
                if (u & (BLOCK - 1)) == BLOCK - 1:
                    acc += math.log(num / den)
                    num = 1.0
                    den = 1.0
            out[c] = acc + math.log(num / den)
        return out


def _cell_bits_numpy(cells_x, cells_y, active, ue_x, ue_y, D, S, A, B, W, table, inv_sp, cov):
    out = np.full(len(cells_x), -np.inf)
    idx = np.flatnonzero(active)
    n_tab = len(table) - 1
    for start in range(0, len(idx), 256):
        sel = idx[start : start + 256]
        d = np.hypot(ue_x[None, :] - cells_x[sel, None], ue_y[None, :] - cells_y[sel, None])
        f = d * inv_sp
        i = np.minimum(f.astype(np.intp), n_tab - 1)
        r = table[i] + (f - i) * (table[i + 1] - table[i])
        serves = (d <= cov) & (d < D[None, :])
        val = np.where(serves, np.log1p(r / (1.0 + A)), np.log1p(S / (1.0 + B + W * r)))
        out[sel] = val.sum(axis=1)
    return out


class OneUAVScorer:
    """Mean-channel sum rate (bit/s) of one UAV at each lattice cell, the others held fixed."""

    def __init__(self, network: Network, lattice: StepLattice, width_m: float, height_m: float):
        self.network = network
        self.lattice = lattice
        cells = lattice.cells_xy_m()
        self.cells_x = np.ascontiguousarray(cells[:, 0])
        self.cells_y = np.ascontiguousarray(cells[:, 1])
        self.table = RxTable(network, math.hypot(width_m, height_m) + lattice.step_m)
        self.bits_to_bps = network.radio.bandwidth_hz / math.log(2.0)

    def score_cells(
        self, ue_xy_m: FloatArray, others_xy_m: FloatArray, active: NDArray[np.bool_] | None = None
    ) -> FloatArray:
        """(n_cells,) sum rate with the UAV at each cell (−inf where `active` is False)."""
        return self.score_points(ue_xy_m, others_xy_m, self.cells_x, self.cells_y, active)

    def score_points(
        self,
        ue_xy_m: FloatArray,
        others_xy_m: FloatArray,
        points_x_m: FloatArray,
        points_y_m: FloatArray,
        active: NDArray[np.bool_] | None = None,
    ) -> FloatArray:
        """(n_points,) sum rate with the UAV at each point (any points inside the area, e.g. a
        window of another lattice; −inf where `active` is False)."""
        ue = np.asarray(ue_xy_m, dtype=np.float64).reshape(-1, 2)
        D, S, A, B, W = ue_state(self.network, ue, np.asarray(others_xy_m).reshape(-1, 2))
        if active is None:
            active = np.ones(len(points_x_m), dtype=np.bool_)
        fn = _cell_bits_numba if _kernels.HAVE_NUMBA else _cell_bits_numpy
        # a block product of BLOCK factors, each ≤ 1 + A + B + S + r_max, must stay finite
        bound = 1.0 + float(np.max(A + B + S, initial=0.0)) + float(self.table.values.max())
        if BLOCK * math.log10(bound) > 300.0:
            fn = _cell_bits_numpy
        nats = fn(
            np.ascontiguousarray(points_x_m, dtype=np.float64),
            np.ascontiguousarray(points_y_m, dtype=np.float64),
            np.ascontiguousarray(active),
            np.ascontiguousarray(ue[:, 0]), np.ascontiguousarray(ue[:, 1]),
            D, S, A, B, W, self.table.values, self.table.inv_spacing, self.table.coverage_m,
        )  # fmt: skip
        return nats * self.bits_to_bps


def lattice_for(context: PlanningContext, grid_size: int | None = None) -> StepLattice:
    """The step lattice through the grid's candidate centres (the exhaustive's positions)."""
    first = context.grid_candidates_xy_m(grid_size)[0]
    return StepLattice.through(first, context.step_m, context.area_width_m, context.area_height_m)


def refine_on_lattice(
    network: Network,
    scorer: OneUAVScorer,
    ue_xy_m: FloatArray,
    start_xy_m: FloatArray,
    max_sweeps: int = 10,
) -> tuple[FloatArray, float]:
    """Coordinate descent on the lattice from `start_xy_m` (M, 2): each UAV in turn moves to its
    best cell anywhere on the lattice with the others held, until a sweep improves nothing.
    Every accepted move is re-scored exactly; the result never scores below the start."""
    pos = np.array(start_xy_m, dtype=np.float64)
    current = sum_rate(network, ue_xy_m, pos)
    for _ in range(max_sweeps):
        improved = False
        for j in range(len(pos)):
            others = np.delete(pos, j, axis=0)
            values = scorer.score_cells(ue_xy_m, others)
            trial = pos.copy()
            trial[j] = scorer.lattice.xy_of(int(np.argmax(values)))
            exact = sum_rate(network, ue_xy_m, trial)
            if exact > current * (1.0 + 1e-12):
                pos, current, improved = trial, exact, True
        if not improved:
            break
    return pos, current


@register_planner(
    "exhaustive-lattice",
    "per-instant reference: the grid exhaustive refined on the step lattice (off the grid)",
)
class LatticeRefinedPlanner(Planner):
    """`exhaustive-lattice`: every instant, the grid exhaustive's optimum refined on the step
    lattice (coordinate descent over every lattice cell per UAV), so the best configuration at
    each instant off the 10×10 grid. Like the exhaustive it teleports (no movement limit): a
    per-instant reference, not a flyable planner."""

    name = "exhaustive-lattice"

    def __init__(self, context: PlanningContext, grid_size: int | None = None) -> None:
        super().__init__(context)
        from uavctl.planners.exhaustive import ExhaustivePlanner

        self.exhaustive = ExhaustivePlanner(context, grid_size)
        self.lattice = lattice_for(context, grid_size)
        self.scorer = OneUAVScorer(
            context.network, self.lattice, context.area_width_m, context.area_height_m
        )
        self.grid_starts: dict[int, FloatArray] = {}  # instant → known grid optimum (a cache)
        self.last_score_bps = math.nan

    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        from uavctl.planners.exhaustive import assign_min_travel

        start = self.grid_starts.get(instant)
        if start is None:
            start = self.exhaustive.plan(ue_xy_m, uav_xy_m, instant)
        pos, self.last_score_bps = refine_on_lattice(
            self.context.network, self.scorer, ue_xy_m, start
        )
        return pos[assign_min_travel(uav_xy_m, pos)]
