"""Compiled kernels behind `CandidateScorer` and the exhaustive planner (numba; optional).

Pure numeric, no I/O. Everything here works on a *kernel layout* of the scorer's tables
(`KernelLayout`): powers divided by the noise power (so 1 + x is "noise plus x"), UEs permuted
and padded into blocks of `block_len` so that a sum of per-UE log2 becomes one log2 of a product
per block, with a proven bound that the product never overflows.

Per-UE association state while BSs are added one at a time (GBS tier first, then UAVs in row
order, which reproduces "ties go to the GBS, then to the lower position in the row"):

- ``D``  horizontal distance to the current server (inf: nobody eligible yet),
- ``S``  received power from the current server,
- ``X``  interference the current server's UE sees from the BSs added so far,
- ``Y``  what a *new* UAV would see as interference if it took the UE: every UAV added so far
  plus, in shared spectrum, every GBS,
- ``W``  1 if a new UAV interferes with the current server (shared spectrum, or a UAV server in
  split spectrum), else 0.

Adding a UAV with power r at eligible distance d: if D <= d the server stays and X += W·r, else
the UAV takes over with X = Y, S = r, D = d, W = 1; always Y += r. The UE's rate is then
log2((1 + X + S) / (1 + X)): no "total minus serving" cancellation.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# Block products of num and den stay inside 2**±BLOCK_LOG2_BUDGET, well inside float64's normal
# range 2**±1022; the margin absorbs the rounding of up to 64 multiplications.
BLOCK_LOG2_BUDGET = 1000.0
MAX_BLOCK_LEN = 64

try:  # numba is optional: without it every caller falls back to numpy
    if os.environ.get("UAVCTL_DISABLE_NUMBA", "") not in ("", "0"):
        raise ImportError("disabled by UAVCTL_DISABLE_NUMBA")
    import numba
    from numba import njit, prange

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None
    HAVE_NUMBA = False


@dataclass(frozen=True)
class KernelLayout:
    """The scorer's tables, noise-normalised, in block-permuted UE order (Upad = n_blocks·L)."""

    # powers are in units of noise × 2**k_u per UE (see make_layout); padding UEs have ratio 1
    rx: FloatArray  # (P, Upad) UAV candidate received power; 0 on padding
    dist: FloatArray  # (P, Upad) horizontal distance if PL ≤ PL_max else inf; inf on padding
    d0: FloatArray  # (Upad,) GBS-tier start state D: nearest GBS distance (inf: no GBS)
    s0: FloatArray  # (Upad,) S: nearest GBS power / noise (0: no GBS)
    x1_0: FloatArray  # (Upad,) 1 + X: 1 + other GBSs' power / noise (a GBS-served UE's N + I)
    y1_0: FloatArray  # (Upad,) 1 + Y: 1 + all GBSs' power / noise in shared spectrum, 1 in split
    w0: FloatArray  # (Upad,) W: 1 in shared spectrum, 0 in split (GBS server, other tier)
    block_len: int
    split: bool

    @property
    def n_blocks(self) -> int:
        return self.rx.shape[1] // self.block_len


def block_permutation(bound_log2: FloatArray) -> tuple[NDArray[np.intp], int]:
    """UE order (−1 = padding) and block length so every block's Σ |log2 factor| ≤ the budget.

    UEs sorted by bound and dealt round-robin into the blocks spread the large ones; the block
    length is halved until the budget holds (length 1 always holds for a finite bound ≤ budget).
    """
    n = len(bound_log2)
    if n == 0:
        return np.full(1, -1, dtype=np.intp), 1
    order = np.argsort(-bound_log2, kind="stable")
    block_len = MAX_BLOCK_LEN
    while True:
        n_blocks = max(1, -(-n // block_len))
        slots = np.full(n_blocks * block_len, -1, dtype=np.intp)
        # sorted UE s goes to block s % n_blocks, slot s // n_blocks
        rank = np.arange(n)
        slots[(rank % n_blocks) * block_len + rank // n_blocks] = order
        sums = np.where(slots >= 0, bound_log2[np.maximum(slots, 0)], 0.0)
        if block_len == 1 or sums.reshape(n_blocks, block_len).sum(1).max() <= BLOCK_LOG2_BUDGET:
            return slots, block_len
        block_len //= 2


def make_layout(
    rx_mw: FloatArray,
    eff_dist_m: FloatArray,
    gbs_dist_m: FloatArray,
    gbs_rx_mw: FloatArray,
    noise_mw: float,
    n_uavs: int,
    split: bool,
    distinct: bool = False,
) -> KernelLayout:
    """Kernel layout from (P, U) UAV tables and (U, G) GBS tables for configurations of n_uavs.

    `distinct`: configurations never repeat a candidate (combinations), which allows a tighter
    overflow bound and so longer blocks.
    """
    n_ue = rx_mw.shape[1]
    rx = rx_mw / noise_mw
    gbs_rx = gbs_rx_mw / noise_mw
    if gbs_dist_m.shape[1] > 0:
        nearest = np.argmin(gbs_dist_m, axis=1)
        rows = np.arange(n_ue)
        d0 = gbs_dist_m[rows, nearest]
        s0 = gbs_rx[rows, nearest]
        others = gbs_rx.copy()
        others[rows, nearest] = 0.0
        x0 = others.sum(axis=1)  # summed without the server: exact, no cancellation
        total = gbs_rx.sum(axis=1)
    else:
        d0 = np.full(n_ue, np.inf)
        s0 = x0 = total = np.zeros(n_ue)
    # num = 1 + X + S ≤ 1 + every GBS + the n_uavs strongest candidates (n_uavs × the strongest
    # if rows may repeat one); den ≤ num and den ≥ 1, so this bounds both block products
    n_cand = rx.shape[0]
    k = max(n_uavs, 1)
    if n_cand == 0:
        uav_max = np.zeros(n_ue)
    elif distinct and k <= n_cand:
        uav_max = -np.partition(-rx, k - 1, axis=0)[:k].sum(axis=0)
    else:
        uav_max = k * rx.max(axis=0)
    bound = np.log2(1.0 + total + uav_max)
    # Every power of UE u (and its "1" of noise) is multiplied by 2**-k_u, an exact scaling that
    # leaves every ratio num/den unchanged but centres the factors: 1 ≤ den ≤ num ≤ 2**bound
    # becomes 2**-k ≤ den', num' ≤ 2**(bound − k), so a block holds twice as many UEs.
    k_u = np.floor(bound / 2.0)
    scale = np.ldexp(1.0, -k_u.astype(np.int64))
    slots, block_len = block_permutation(np.maximum(bound - k_u, k_u) + 1.0)
    pad = slots < 0

    def per_ue(values: FloatArray, fill: float, scaled: bool = True) -> FloatArray:
        out = np.full((*values.shape[:-1], len(slots)), fill)
        out[..., ~pad] = (values * scale if scaled else values)[..., slots[~pad]]
        return out

    return KernelLayout(
        rx=per_ue(rx, 0.0),
        dist=per_ue(eff_dist_m, np.inf, scaled=False),
        d0=per_ue(d0, np.inf, scaled=False),
        s0=per_ue(s0, 0.0),
        x1_0=per_ue(1.0 + x0, 1.0),
        y1_0=per_ue(1.0 + (np.zeros(n_ue) if split else total), 1.0),
        w0=per_ue(np.zeros(n_ue) if split else np.ones(n_ue), 0.0 if split else 1.0, False),
        block_len=block_len,
        split=split,
    )


if HAVE_NUMBA:
    # reassoc only: lets LLVM vectorise the block products (a reordering of factors ≥ 1, whose
    # effect is ~1e-16 relative); no other fast-math licence, so comparisons and inf handling
    # stay IEEE. Numba-level inlining applies the caller's flags, so every kernel carries them.
    _FAST = {"reassoc"}

    @njit(cache=True, fastmath=_FAST, inline="always")
    def add_uav(D, S, X1, Y1, W, rx_row, dist_row, oD, oS, oX1, oY1, oW):  # pragma: no cover
        """State (D, S, X1, Y1, W) plus one UAV candidate → (oD, …); may be the same arrays."""
        for u in range(D.shape[0]):
            r = rx_row[u]
            d = dist_row[u]
            d_cur = D[u]
            s_cur = S[u]
            x_cur = X1[u]
            y_cur = Y1[u]
            w_cur = W[u]
            stays = d_cur <= d  # ties stay with the earlier BS (GBS first, then row order)
            oX1[u] = (x_cur + w_cur * r) if stays else y_cur
            oS[u] = s_cur if stays else r
            oD[u] = d_cur if stays else d
            oW[u] = w_cur if stays else 1.0
            oY1[u] = y_cur + r

    @njit(cache=True, fastmath=_FAST, inline="always")
    def last_uav_log2(D, S, X1, Y1, W, rx_row, dist_row, block_len, split):  # pragma: no cover
        """Σ_u log2(num/den) after adding one more UAV; X1 = 1 + X, Y1 = 1 + Y (noise units).

        Each block's products are split by frexp into mantissas and exponents, so one log2 per
        call suffices (a libm log2 per block cost as much as the block itself).
        """
        mant_n = 1.0
        mant_d = 1.0
        expo = 0
        n_blocks = D.shape[0] // block_len
        for b in range(n_blocks):
            pn = 1.0
            pd = 1.0
            if split:
                for v in range(block_len):
                    u = b * block_len + v
                    # plain loads first, then value selects: keeps the loop branch-free
                    r = rx_row[u]
                    x1 = X1[u]
                    y1 = Y1[u]
                    s = S[u]
                    w = W[u]
                    stays = D[u] <= dist_row[u]
                    den_stay = x1 + w * r
                    den = den_stay if stays else y1
                    num = (den_stay + s) if stays else (y1 + r)
                    pn *= num
                    pd *= den
            else:
                # shared spectrum: X + S = Y whoever serves, so num = 1 + Y + r either way
                for v in range(block_len):
                    u = b * block_len + v
                    r = rx_row[u]
                    x1 = X1[u]
                    y1 = Y1[u]
                    stays = D[u] <= dist_row[u]
                    num = y1 + r
                    den = (x1 + r) if stays else y1
                    pn *= num
                    pd *= den
            m, e = math.frexp(pn)
            mant_n *= m
            expo += e
            m, e = math.frexp(pd)
            mant_d *= m
            expo -= e
            if mant_n < 1e-250 or mant_d < 1e-250:  # mantissas ≥ 0.5: after ~800 blocks
                m, e = math.frexp(mant_n)
                mant_n = m
                expo += e
                m, e = math.frexp(mant_d)
                mant_d = m
                expo -= e
        return expo + np.log2(mant_n / mant_d)

    @njit(cache=True, parallel=True, fastmath=_FAST)
    def score_rows(
        rx, dist, d0, s0, x1_0, y1_0, w0, block_len, split, idx, n_tasks, out
    ):  # pragma: no cover - compiled
        """out[k] = Σ_u log2(1 + SINR_u) of configuration row idx[k] (candidate indices)."""
        n_rows, n_uav = idx.shape
        n_ue = rx.shape[1]
        n_tasks = max(1, min(n_rows, n_tasks))
        for t in prange(n_tasks):
            D = np.empty(n_ue)
            S = np.empty(n_ue)
            X1 = np.empty(n_ue)
            Y1 = np.empty(n_ue)
            W = np.empty(n_ue)
            no_rx = np.zeros(n_ue)  # for rows with M = 0: a last "UAV" that adds nothing
            no_dist = np.full(n_ue, np.inf)
            # contiguous share of the rows per task: rows cost the same
            lo = t * n_rows // n_tasks
            hi = (t + 1) * n_rows // n_tasks
            for k in range(lo, hi):
                # the state before the last UAV: the GBS tier, plus all but the last UAV
                if n_uav >= 2:
                    p = idx[k, 0]
                    add_uav(d0, s0, x1_0, y1_0, w0, rx[p], dist[p], D, S, X1, Y1, W)
                    for j in range(1, n_uav - 1):
                        p = idx[k, j]
                        add_uav(D, S, X1, Y1, W, rx[p], dist[p], D, S, X1, Y1, W)
                else:
                    D[:] = d0
                    S[:] = s0
                    X1[:] = x1_0
                    Y1[:] = y1_0
                    W[:] = w0
                if n_uav >= 1:
                    last_rx = rx[idx[k, n_uav - 1]]
                    last_dist = dist[idx[k, n_uav - 1]]
                else:
                    last_rx = no_rx
                    last_dist = no_dist
                out[k] = last_uav_log2(D, S, X1, Y1, W, last_rx, last_dist, block_len, split)

    @njit(cache=True, parallel=True, fastmath=_FAST)
    def score_appended(
        rx, dist, d0, s0, x1_0, y1_0, w0, block_len, split, prefix, cand, n_tasks, out
    ):  # pragma: no cover - compiled
        """out[k] = score_rows of the row [*prefix, cand[k]], the prefix's state built once.

        The same add_uav / last_uav_log2 steps in the same order as `score_rows` (the same values
        to ~1e-16: LLVM may reassociate the block products differently in the two kernels), at
        (M − 1 + K)·U instead of K·M·U.
        """
        n_ue = rx.shape[1]
        D = d0.copy()
        S = s0.copy()
        X1 = x1_0.copy()
        Y1 = y1_0.copy()
        W = w0.copy()
        for j in range(prefix.shape[0]):
            p = prefix[j]
            add_uav(D, S, X1, Y1, W, rx[p], dist[p], D, S, X1, Y1, W)
        n_rows = cand.shape[0]
        n_tasks = max(1, min(n_rows, n_tasks))
        for t in prange(n_tasks):
            lo = t * n_rows // n_tasks
            hi = (t + 1) * n_rows // n_tasks
            for k in range(lo, hi):
                c = cand[k]
                out[k] = last_uav_log2(D, S, X1, Y1, W, rx[c], dist[c], block_len, split)
        return n_ue

    @njit(cache=True, fastmath=_FAST, inline="always")
    def completion_bound_log2(S, X1, Y1, best_new, block_len):  # pragma: no cover - compiled
        """Upper bound on Σ_u log2(1 + SINR_u) over every superset of the current state.

        Adding BSs only adds interference to a UE's server (den ≥ X1) and a newcomer sees at
        least the current Y (den ≥ Y1); a newcomer's power is ≤ best_new[u], the strongest
        eligible candidate still to come. So each UE's rate ≤ max(log2(1 + S/X1),
        log2(1 + best_new/Y1)); the larger ratio is picked by cross-multiplication.
        """
        mant_n = 1.0
        mant_d = 1.0
        expo = 0
        n_blocks = S.shape[0] // block_len
        for b in range(n_blocks):
            pn = 1.0
            pd = 1.0
            for v in range(block_len):
                u = b * block_len + v
                x1 = X1[u]
                y1 = Y1[u]
                n_stay = x1 + S[u]
                n_new = y1 + best_new[u]
                new_better = n_new * x1 > n_stay * y1
                pn *= n_new if new_better else n_stay
                pd *= y1 if new_better else x1
            m, e = math.frexp(pn)
            mant_n *= m
            expo += e
            m, e = math.frexp(pd)
            mant_d *= m
            expo -= e
            if mant_n < 1e-250 or mant_d < 1e-250:
                m, e = math.frexp(mant_n)
                mant_n = m
                expo += e
                m, e = math.frexp(mant_d)
                mant_d = m
                expo -= e
        return expo + np.log2(mant_n / mant_d)

    @njit(cache=True, parallel=True, fastmath=_FAST)
    def best_prefix_completion(
        rx,
        dist,
        d0,
        s0,
        x1_0,
        y1_0,
        w0,
        block_len,
        split,
        prefixes,
        best_after,
        incumbent,
        n_tasks,
    ):  # pragma: no cover - compiled
        """Best (prefix row, c, d) over prefix ∪ {c, d}, last(prefix) < c < d < P.

        Exact branch and bound: a prefix, or a prefix ∪ {c}, is skipped when its
        `completion_bound_log2` (with best_after[i] = strongest eligible candidate > i − 1) is
        below the best value known (`incumbent`, a value some configuration reaches, or any
        task's best so far) by more than a 1e-9 relative margin for rounding. A skipped branch
        thus holds no configuration within the margin of the optimum, so ties still resolve to
        the lexicographically first configuration.

        Returns per task (best Σ log2, prefix row, c, d); the caller reduces across tasks.
        Tasks take prefix rows interleaved (t, t + n_tasks, …): rows with a small last index
        carry most of the work, so interleaving balances the threads.
        """
        n_rows, n_pre = prefixes.shape
        n_cand, n_ue = rx.shape
        best_val = np.full(n_tasks, -np.inf)
        best_row = np.full(n_tasks, -1, dtype=np.int64)
        best_c = np.full(n_tasks, -1, dtype=np.int64)
        best_d = np.full(n_tasks, -1, dtype=np.int64)
        for t in prange(n_tasks):
            D = d0.copy()
            S = s0.copy()
            X1 = x1_0.copy()
            Y1 = y1_0.copy()
            W = w0.copy()
            Dc = np.empty(n_ue)
            Sc = np.empty(n_ue)
            Xc = np.empty(n_ue)
            Yc = np.empty(n_ue)
            Wc = np.empty(n_ue)
            for k in range(t, n_rows, n_tasks):
                last = -1
                D[:] = d0
                S[:] = s0
                X1[:] = x1_0
                Y1[:] = y1_0
                W[:] = w0
                for j in range(n_pre):  # one call site: each inlined copy costs compile time
                    p = prefixes[k, j]
                    add_uav(D, S, X1, Y1, W, rx[p], dist[p], D, S, X1, Y1, W)
                    last = p
                if last + 2 >= n_cand:
                    continue
                # racy reads of other tasks' bests are fine: each is a value some config reaches
                known = max(incumbent, best_val.max())
                cut = known - 1e-9 * abs(known)
                if completion_bound_log2(S, X1, Y1, best_after[last + 1], block_len) < cut:
                    continue
                for c in range(last + 1, n_cand - 1):
                    add_uav(D, S, X1, Y1, W, rx[c], dist[c], Dc, Sc, Xc, Yc, Wc)
                    known = max(incumbent, best_val[t])
                    cut = known - 1e-9 * abs(known)
                    if completion_bound_log2(Sc, Xc, Yc, best_after[c + 1], block_len) < cut:
                        continue
                    for d in range(c + 1, n_cand):
                        v = last_uav_log2(Dc, Sc, Xc, Yc, Wc, rx[d], dist[d], block_len, split)
                        if v > best_val[t]:  # strict: the first in lexicographic order wins ties
                            best_val[t] = v
                            best_row[t] = k
                            best_c[t] = c
                            best_d[t] = d
        return best_val, best_row, best_c, best_d


def default_tasks() -> int:
    """Work items per parallel kernel call: a few per thread, so uneven ones balance out."""
    return 8 * (numba.get_num_threads() if HAVE_NUMBA else 1)
