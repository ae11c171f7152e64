"""Exhaustive planner: the exact joint optimum of all UAVs over a G×G grid of candidate positions.

UAVs are interchangeable on the mean channel at a common altitude, so the search runs over the
C(P, M) unordered combinations without repetition of the P = G² candidates (G = 10, M = 4:
3 921 225 configurations). It is the upper bound the other planners are measured against.

Backends of `best_combination` (all exact, same tie rule: the lexicographically first
combination among those with the largest sum rate):

- ``numba``: compiled branch and bound (`uavctl.netmodel._kernels.best_prefix_completion`):
  every (M−2)-prefix, then the last two UAVs in nested loops over noise-normalised,
  block-permuted tables; a prefix or prefix+1 whose provable upper bound is below the best
  known value is skipped. Memory: O(P·U) tables plus O(threads·U) scratch, ~2 MB for
  P = 100, U = 500 (plus the prefix index chunk for M ≥ 5).
- ``numpy``: the same search vectorised over the suffix pairs (c, d) of each prefix, with the
  same bound at the prefix and prefix+1 level. Peak memory ≈ 12 arrays of chunk × U_pad
  float64 (chunk = 2048 pairs, U = 500: ~100 MB).
- ``scorer``: plain enumeration of every combination in chunks through
  `CandidateScorer.score`; slow, no pruning, the reference for the other two.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavctl.netmodel import _kernels
from uavctl.netmodel.network import CandidateScorer, Network
from uavctl.planners.base import (
    FloatArray,
    PerInstantPlanner,
    PlanningContext,
    assign_min_travel,
)
from uavctl.planners.registry import register_planner

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

# "torch": the scorer enumeration on `uavctl.netmodel.torch_eval` (CUDA when present)
Backend = Literal["auto", "numba", "numpy", "scorer", "torch"]
BACKENDS: tuple[Backend, ...] = ("auto", "numba", "numpy", "scorer", "torch")
IntArray = NDArray[np.intp]

# a branch is skipped only if its bound is below the best known value by this relative margin,
# far above the ~1e-13 rounding of either, so pruning never drops a (near-)optimal configuration
PRUNE_MARGIN = 1e-9
DEFAULT_PAIR_CHUNK = 2048  # numpy backend: suffix pairs scored at once
DEFAULT_PREFIX_CHUNK = 1 << 14  # prefixes per kernel call for M ≥ 5
DEFAULT_SCORER_CHUNK = 1 << 16  # scorer backend: combinations per call
# `optimal_positions` beyond this many combinations (e.g. 16 UAVs on 144 candidates: ~1e20) uses
# `best_local_search` instead: exact search is infeasible there (see docs/scale.md for its gap)
EXACT_COMBINATIONS_LIMIT = 10**11


__all__ = [
    "BACKENDS",
    "ExhaustivePlanner",
    "LocalSearchPlanner",
    "assign_min_travel",  # min-travel matching lives in planners.base; re-exported here
    "best_combination",
    "best_local_search",
    "optimal_positions",
]


def _combinations_chunks(n: int, k: int, chunk: int) -> Iterator[IntArray]:
    """All k-combinations of range(n) in lexicographic order, as (≤ chunk, k) arrays."""
    it = itertools.combinations(range(n), k)
    while True:
        flat = np.fromiter(
            itertools.chain.from_iterable(itertools.islice(it, chunk)), dtype=np.intp
        )
        if flat.size == 0 and k > 0:
            return
        yield flat.reshape(-1, k) if k > 0 else np.zeros((1, 0), dtype=np.intp)
        if k == 0:
            return


def _best_after(layout: _kernels.KernelLayout) -> FloatArray:
    """(P+1, Upad): row i = per UE the strongest eligible candidate with index ≥ i (0 if none)."""
    eligible = np.where(np.isfinite(layout.dist), layout.rx, 0.0)
    out = np.zeros((eligible.shape[0] + 1, eligible.shape[1]))
    out[:-1] = np.maximum.accumulate(eligible[::-1], axis=0)[::-1]
    return out


def local_search(scorer: CandidateScorer, n_uavs: int, max_sweeps: int = 20) -> IntArray:
    """A good (not necessarily optimal) combination: greedy build, then coordinate sweeps.

    Gives the exact search an incumbent to prune against; costs a few thousand scored rows.
    """
    n_cand = scorer.n_candidates
    chosen: list[int] = []
    for _ in range(n_uavs):
        free = np.setdiff1d(np.arange(n_cand), chosen)
        scores = scorer.score_appended(chosen, free, layout_uavs=n_uavs)
        chosen.append(int(free[np.argmax(scores)]))
    return coordinate_sweeps(scorer, chosen, max_sweeps)[0]


def _lex_better(
    value: float, combo: tuple[int, ...], best: float, best_combo: tuple[int, ...]
) -> bool:
    return value > best or (value == best and combo < best_combo)


def _search_numba(
    scorer: CandidateScorer, n_uavs: int, incumbent: IntArray, prune: bool, chunk: int
) -> tuple[IntArray, float]:
    lay = scorer.kernel_layout(n_uavs, distinct=True)
    if prune:
        best_after = _best_after(lay)
        inc_bits = float(scorer.score(incumbent[None])[0]) / scorer.network.radio.bandwidth_hz
    else:  # an infinite bound never prunes
        best_after = np.full((lay.rx.shape[0] + 1, lay.rx.shape[1]), np.inf)
        inc_bits = -np.inf
    best_val = -np.inf
    best_combo: tuple[int, ...] = ()
    n_tasks = _kernels.default_tasks()
    for prefixes in _combinations_chunks(scorer.n_candidates, n_uavs - 2, chunk):
        pre = np.ascontiguousarray(prefixes, dtype=np.int64)
        vals, rows, cs, ds = _kernels.best_prefix_completion(
            lay.rx, lay.dist, lay.d0, lay.s0, lay.x1_0, lay.y1_0, lay.w0, lay.block_len,
            lay.split, pre, best_after, max(inc_bits, best_val), n_tasks,
        )  # fmt: skip
        for t in range(len(vals)):
            if rows[t] < 0:
                continue
            combo = (*map(int, pre[rows[t]]), int(cs[t]), int(ds[t]))
            if _lex_better(float(vals[t]), combo, best_val, best_combo):
                best_val, best_combo = float(vals[t]), combo
    if not best_combo:  # everything pruned: only possible if the incumbent is the optimum
        return incumbent, inc_bits
    return np.array(best_combo, dtype=np.intp), best_val


def _state_numpy(
    lay: _kernels.KernelLayout, combo: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """(D, S, X1, Y1, W) after the GBS tier and the UAVs of `combo`, added in order."""
    D, S, X1, Y1, W = lay.d0, lay.s0, lay.x1_0, lay.y1_0, lay.w0
    for p in np.asarray(combo, dtype=np.intp).reshape(-1):
        r, d = lay.rx[p], lay.dist[p]
        stays = d >= D  # ties stay with the earlier BS
        X1 = np.where(stays, X1 + W * r, Y1)
        S = np.where(stays, S, r)
        D = np.where(stays, D, d)
        W = np.where(stays, W, 1.0)
        Y1 = Y1 + r
    return D, S, X1, Y1, W


def _block_log2(num: FloatArray, den: FloatArray, block_len: int) -> FloatArray:
    """(…, Upad) per-UE num/den → (…,) Σ log2(num/den), one product per block (no overflow)."""
    shape = (*num.shape[:-1], num.shape[-1] // block_len, block_len)
    pn = num.reshape(shape).prod(-1)
    pd = den.reshape(shape).prod(-1)
    return (np.log2(pn) - np.log2(pd)).sum(-1)


def _bound_numpy(
    S: FloatArray, X1: FloatArray, Y1: FloatArray, best_new: FloatArray, block_len: int
) -> FloatArray:
    """numpy twin of `_kernels.completion_bound_log2`, broadcast over leading axes."""
    n_stay = X1 + S
    n_new = Y1 + best_new
    new_better = n_new * X1 > n_stay * Y1
    return _block_log2(np.where(new_better, n_new, n_stay), np.where(new_better, Y1, X1), block_len)


def _search_numpy(
    scorer: CandidateScorer, n_uavs: int, incumbent: IntArray, prune: bool, chunk: int
) -> tuple[IntArray, float]:
    lay = scorer.kernel_layout(n_uavs, distinct=True)
    n_cand, L = lay.rx.shape[0], lay.block_len
    best_after = _best_after(lay)
    pairs = np.array(list(itertools.combinations(range(n_cand), 2)), dtype=np.intp)
    best_val = -np.inf
    best_combo: tuple[int, ...] = ()
    if prune:
        best_val = float(scorer.score(incumbent[None])[0]) / scorer.network.radio.bandwidth_hz
        best_combo = tuple(int(i) for i in incumbent)
    for start in range(0, len(pairs), chunk):
        # suffix pair tables for this chunk (pairs sorted by c): min distance, the closer's
        # power (c wins ties), the other's power, the sum
        block = pairs[start : start + chunk]
        rc, rd = lay.rx[block[:, 0]], lay.rx[block[:, 1]]
        dc, dd = lay.dist[block[:, 0]], lay.dist[block[:, 1]]
        d_closer = dd < dc
        Dp = np.where(d_closer, dd, dc)
        Xp = np.where(d_closer, rc, rd)
        Tp = rc + rd
        for prefix in _combinations_chunks(n_cand, n_uavs - 2, DEFAULT_PREFIX_CHUNK):
            for row in prefix:
                last = int(row[-1]) if len(row) else -1
                valid = block[:, 0] > last
                if not valid.any():
                    continue
                D, S, X1, Y1, W = _state_numpy(lay, row)
                cut = best_val - PRUNE_MARGIN * abs(best_val)
                if prune and _bound_numpy(S, X1, Y1, best_after[last + 1], L) < cut:
                    continue
                if prune:
                    # prefix ∪ {c} for each c of the chunk: skip the pairs of hopeless c
                    cs = np.unique(block[valid, 0])
                    r, d = lay.rx[cs], lay.dist[cs]
                    stays = d >= D  # ties stay with the earlier BS
                    Sc = np.where(stays, S, r)
                    Xc = np.where(stays, X1 + W * r, Y1)
                    keep_c = _bound_numpy(Sc, Xc, Y1 + r, best_after[cs + 1], L) >= cut
                    valid &= np.isin(block[:, 0], cs[keep_c])
                sel = np.flatnonzero(valid)
                if sel.size == 0:
                    continue
                stay = Dp[sel] >= D
                if lay.split:
                    den = np.where(stay, X1 + W * Tp[sel], Y1 + Xp[sel])
                    num = np.where(stay, den + S, Y1 + Tp[sel])
                else:  # X + S = Y whoever serves
                    num = Y1 + Tp[sel]
                    den = np.where(stay, X1 + Tp[sel], Y1 + Xp[sel])
                bits = _block_log2(num, den, L)
                k = int(np.argmax(bits))  # first maximum = lexicographically first in chunk
                combo = (*map(int, row), *map(int, block[sel[k]]))
                if _lex_better(float(bits[k]), combo, best_val, best_combo):
                    best_val, best_combo = float(bits[k]), combo
    return np.array(best_combo, dtype=np.intp), best_val


def _search_scorer(scorer: CandidateScorer, n_uavs: int, chunk: int) -> tuple[IntArray, float]:
    best_val, best_combo = -np.inf, np.zeros(0, dtype=np.intp)
    for rows in _combinations_chunks(scorer.n_candidates, n_uavs, chunk):
        scores = scorer.score(rows)
        k = int(np.argmax(scores))
        if scores[k] > best_val:  # strict: chunks come in lexicographic order
            best_val, best_combo = float(scores[k]), rows[k].copy()
    return best_combo, best_val


def best_combination(
    scorer: CandidateScorer,
    n_uavs: int,
    *,
    backend: Backend = "auto",
    chunk: int | None = None,
    prune: bool = True,
) -> tuple[IntArray, float]:
    """The exact best unordered combination of `n_uavs` distinct candidates.

    Returns (indices ascending (M,), sum rate bit/s on the mean channel). `backend` "auto" is
    numba when importable, else numpy. `chunk`: pairs (numpy), prefixes per kernel call
    (numba, M ≥ 5) or combinations per call (scorer); it bounds memory, not the result.
    `prune=False` disables branch and bound (for checking it).
    """
    n_cand = scorer.n_candidates
    if not 1 <= n_uavs <= n_cand:
        raise ValueError(f"need 1 ≤ n_uavs ≤ {n_cand} candidates, got {n_uavs}")
    if backend == "auto":
        backend = "numba" if _kernels.HAVE_NUMBA else "numpy"
    if backend == "numba" and not _kernels.HAVE_NUMBA:
        raise RuntimeError("backend 'numba' requested but numba is not importable")
    bandwidth_hz = scorer.network.radio.bandwidth_hz
    if backend == "scorer":
        return _search_scorer(scorer, n_uavs, chunk or DEFAULT_SCORER_CHUNK)
    if backend == "torch":  # plain enumeration, batched on torch tensors (a GPU when present)
        from uavctl.netmodel.torch_eval import TorchCandidateScorer

        torch_scorer = TorchCandidateScorer(scorer)
        return _search_scorer(torch_scorer, n_uavs, chunk or DEFAULT_SCORER_CHUNK)  # type: ignore[arg-type]
    if n_uavs == 1:
        scores = scorer.score(np.arange(n_cand)[:, None])
        k = int(np.argmax(scores))
        return np.array([k], dtype=np.intp), float(scores[k])
    incumbent = local_search(scorer, n_uavs) if prune else np.zeros(0, dtype=np.intp)
    if backend == "numba":
        idx, bits = _search_numba(scorer, n_uavs, incumbent, prune, chunk or DEFAULT_PREFIX_CHUNK)
    elif backend == "numpy":
        idx, bits = _search_numpy(scorer, n_uavs, incumbent, prune, chunk or DEFAULT_PAIR_CHUNK)
    else:
        raise ValueError(f"unknown backend {backend!r}; known: auto, numba, numpy, scorer")
    return idx, bits * bandwidth_hz


def optimal_positions(
    network: Network, ue_xy_m: ArrayLike, candidates_xy_m: ArrayLike, n_uavs: int
) -> FloatArray:
    """(M, 2) jointly optimal UAV positions among the candidates (ascending candidate order).

    Beyond `EXACT_COMBINATIONS_LIMIT` combinations (large fleets) the best local search instead.
    """
    candidates = np.asarray(candidates_xy_m, dtype=np.float64).reshape(-1, 2)
    scorer = CandidateScorer(network, ue_xy_m, candidates)
    if math.comb(len(candidates), n_uavs) > EXACT_COMBINATIONS_LIMIT:
        return candidates[best_local_search(scorer, n_uavs, ue_xy_m)]
    idx, _ = best_combination(scorer, n_uavs)
    return candidates[idx]


@register_planner(
    "exhaustive",
    "the exact joint optimum on the G×G grid every instant (the upper bound)",
    argument="BACKEND",
    choices=BACKENDS,
)
class ExhaustivePlanner(PerInstantPlanner):
    """Moves the UAVs to the jointly optimal grid positions every instant (the upper bound).

    The chosen positions go to the UAVs so that total travel is minimal, so a UAV keeps its
    position when it is already optimal. `last_score_bps` / `last_indices` record the decision.
    `exhaustive:torch` runs the enumeration on torch tensors (CUDA when present).
    """

    name = "exhaustive"

    def __init__(
        self, context: PlanningContext, grid_size: int | None = None, backend: Backend = "auto"
    ) -> None:
        super().__init__(context)
        self.grid_size = grid_size or context.grid_size or 10
        self.candidates_xy_m = context.grid_candidates_xy_m(self.grid_size)
        self.backend: Backend = backend
        self.last_score_bps = math.nan
        self.last_indices: IntArray | None = None

    @classmethod
    def from_spec(
        cls, context: PlanningContext, scenario: Scenario | None, argument: str | None
    ) -> ExhaustivePlanner:
        return cls(context, backend=argument or "auto")  # type: ignore[arg-type]

    def decide(self, ue_xy_m: FloatArray, instant: int) -> FloatArray:
        scorer = CandidateScorer(self.context.network, ue_xy_m, self.candidates_xy_m)
        idx, score = best_combination(scorer, self.context.n_uavs, backend=self.backend)
        self.last_indices, self.last_score_bps = idx, score
        return self.candidates_xy_m[idx]


def coordinate_sweeps(
    scorer: CandidateScorer, start: ArrayLike, max_sweeps: int = 20
) -> tuple[IntArray, float]:
    """Coordinate-wise exhaustive search from `start`: re-place one UAV at a time, best move.

    Each sweep scores, for every UAV, all free candidates with the others fixed; stops when a
    sweep improves nothing (a local optimum: no single UAV move helps). → (indices ascending, bps).
    """
    n_cand = scorer.n_candidates
    chosen = [int(i) for i in np.asarray(start, dtype=np.intp)]
    if not chosen:
        return np.zeros(0, dtype=np.intp), float(scorer.score(np.zeros((1, 0), np.intp))[0])
    # scored by the candidates' own path below, so that staying never reads as an improvement
    current = float(scorer.score_appended(chosen[:-1], chosen[-1:])[0])
    for _ in range(max_sweeps):
        improved = False
        for slot in range(len(chosen)):
            others = chosen[:slot] + chosen[slot + 1 :]
            free = np.setdiff1d(np.arange(n_cand), others)
            scores = scorer.score_appended(others, free)  # the rows [*others, f], f in free
            k = int(np.argmax(scores))
            if scores[k] > current * (1.0 + 1e-12):
                chosen[slot], current, improved = int(free[k]), float(scores[k]), True
        if not improved:
            break
    return np.sort(np.array(chosen, dtype=np.intp)), current


def kmeans_start(scorer: CandidateScorer, n_uavs: int, ue_xy_m: ArrayLike, seed: int) -> IntArray:
    """K-means centres of the UEs snapped to distinct nearest candidates (a local-search start)."""
    from uavctl.planners.simple import kmeans

    ue = np.asarray(ue_xy_m, dtype=np.float64).reshape(-1, 2)
    centres = kmeans(ue, n_uavs, np.random.default_rng([seed, 0x4C53]), restarts=4)
    cand = scorer.candidates_xy_m
    taken: list[int] = []
    for c in centres:
        order = np.argsort(np.linalg.norm(cand - c, axis=1), kind="stable")
        taken.append(int(next(i for i in order if int(i) not in taken)))
    return np.array(taken, dtype=np.intp)


def best_local_search(
    scorer: CandidateScorer, n_uavs: int, ue_xy_m: ArrayLike, seed: int = 0
) -> IntArray:
    """The better of two local searches: greedy build + sweeps, and K-means start + sweeps.

    The scalable reference for fleets where the exact search is infeasible (docs/scale.md).
    """
    greedy = local_search(scorer, n_uavs)
    g_idx, g_bps = coordinate_sweeps(scorer, greedy)
    k_idx, k_bps = coordinate_sweeps(scorer, kmeans_start(scorer, n_uavs, ue_xy_m, seed))
    return k_idx if k_bps > g_bps else g_idx


@register_planner(
    "local",
    "local search on the grid from greedy and K-means starts (large fleets)",
)
class LocalSearchPlanner(PerInstantPlanner):
    """`local`: `best_local_search` on the grid every instant (no optimality guarantee).

    Per instant it depends only on the UEs and the instant (K-means seeded per instant), like the
    exhaustive planner, so `uavctl eval --workers` splits it over the horizon.
    """

    name = "local"

    def __init__(self, context: PlanningContext, grid_size: int | None = None) -> None:
        super().__init__(context)
        self.grid_size = grid_size or context.grid_size or 10
        self.candidates_xy_m = context.grid_candidates_xy_m(self.grid_size)
        self.last_score_bps = math.nan
        self.last_indices: IntArray | None = None

    def decide(self, ue_xy_m: FloatArray, instant: int) -> FloatArray:
        scorer = CandidateScorer(self.context.network, ue_xy_m, self.candidates_xy_m)
        idx = best_local_search(scorer, self.context.n_uavs, ue_xy_m, seed=instant)
        self.last_indices = idx
        self.last_score_bps = float(scorer.score(idx[None])[0])
        return self.candidates_xy_m[idx]
