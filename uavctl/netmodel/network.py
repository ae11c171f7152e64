"""SINR, association, rates and sum rate of a UAV-assisted network (the paper's Section II).

Shapes: U UEs, M UAVs, G ground base stations (GBSs), K candidate UAV configurations.
Positions are metres in the scenario's x (east) / y (north) frame. UAV positions are either
(…, M, 2) at the network's common altitude or (…, M, 3) with their own heights (reported
positions from flown vehicles). Base-station index order everywhere: UAVs 0..M−1, then GBSs
M..M+G−1.

Association (the paper's constraints C1–C3, with PL_max): each UE is served by exactly one BS,
the nearest in horizontal distance among all GBSs and those UAVs whose mean A2G path loss to the
UE is ≤ PL_max. GBSs are always eligible. Ties go to the GBS, then to the lower UAV index.
PL_max thus bounds a UAV's cell: beyond its coverage radius a UAV only interferes.

The link tables and the SINR rule live in `uavctl.netmodel.links` (`LinkTables`), shared with
the torch path, the compiled kernels' inputs and the training environment.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavctl.netmodel._xp import NUMPY
from uavctl.netmodel.channel import (
    A2G_ENVIRONMENTS,
    GROUND_PATH_LOSS_PRESETS,
    A2GEnvironment,
    GroundPathLoss,
    dbm_to_mw,
)
from uavctl.netmodel.links import (
    LinkTables,
    appended_rows_log_rate,
    candidate_rows_log_rate,
    each_alone_log_rate,
    ground_tables,
)

Spectrum = Literal["shared", "split"]
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RadioConfig:
    """Everything about the radio link that is not a position."""

    a2g: A2GEnvironment = A2G_ENVIRONMENTS["paper"]
    ground: GroundPathLoss = GROUND_PATH_LOSS_PRESETS["paper"]
    carrier_hz: float = 2e9
    pl_max_db: float = 103.0
    uav_tx_dbm: float = 37.0
    gbs_tx_dbm: float = 40.0
    noise_dbm_per_hz: float = -174.0
    bandwidth_hz: float = 1e6
    spectrum: Spectrum = "shared"

    @cached_property  # a frozen dataclass: computed once per radio (it is in every SINR)
    def noise_mw(self) -> float:
        """σ² = N0 + 10·log10(B), in mW."""
        return float(dbm_to_mw(self.noise_dbm_per_hz + 10.0 * np.log10(self.bandwidth_hz)))


@dataclass(frozen=True)
class Network:
    """The fixed part of a network: radio settings, GBS positions and the UAVs' common altitude."""

    radio: RadioConfig
    gbs_xy_m: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    uav_height_m: float = 200.0

    @property
    def n_gbs(self) -> int:
        return int(np.asarray(self.gbs_xy_m).shape[0])


@dataclass(frozen=True)
class NetworkSnapshot:
    """Result of evaluating one UAV configuration against one UE snapshot."""

    serving_bs: NDArray[np.int64]  # (U,) index into UAVs then GBSs
    sinr_db: FloatArray  # (U,)
    rate_bps: FloatArray  # (U,)
    sum_rate_bps: float

    def ues_per_bs(self, n_bs: int) -> NDArray[np.int64]:
        """UEs served by each BS (UAVs then GBSs); unserved UEs (index −1) are not counted."""
        return np.bincount(self.serving_bs[self.serving_bs >= 0], minlength=n_bs)


def evaluate(
    network: Network,
    ue_xy_m: ArrayLike,
    uav_pos_m: ArrayLike,
    fading: FloatArray | None = None,
) -> NetworkSnapshot:
    """Association, SINR and rates for one configuration.

    `fading`: (U, M+G) power gains h (UAVs then GBSs) or None for the mean channel (h = 1).
    """
    ue_xy = np.asarray(ue_xy_m, dtype=np.float64).reshape(-1, 2)
    links = LinkTables.build(network, ue_xy, np.asarray(uav_pos_m, dtype=np.float64), xp=NUMPY)
    serving, sinr = links.faded(fading).association_sinr()
    rate = network.radio.bandwidth_hz * np.log2(1.0 + sinr)
    with np.errstate(divide="ignore"):  # an unserved UE has SINR 0: −inf dB
        sinr_db = 10.0 * np.log10(sinr)
    return NetworkSnapshot(serving, sinr_db, rate, float(rate.sum()))


def sum_rate(
    network: Network, ue_xy_m: ArrayLike, uav_pos_m: ArrayLike, fading: FloatArray | None = None
) -> float:
    """Sum rate in bit/s of one configuration."""
    return evaluate(network, ue_xy_m, uav_pos_m, fading).sum_rate_bps


def sum_rate_batch(
    network: Network,
    ue_xy_m: ArrayLike,
    uav_pos_batch_m: ArrayLike,
    fading: FloatArray | None = None,
    chunk_size: int = 256,
) -> FloatArray:
    """Sum rates of K arbitrary configurations (K, M, 2|3) against one UE snapshot → (K,).

    Exact (computes every path loss). For many configurations drawn from a fixed set of candidate
    positions, `CandidateScorer` is far faster.
    """
    ue_xy = np.asarray(ue_xy_m, dtype=np.float64).reshape(-1, 2)
    batch = np.asarray(uav_pos_batch_m, dtype=np.float64)
    ground = ground_tables(network, ue_xy, xp=NUMPY)  # configuration-independent: once
    out = np.empty(batch.shape[0])
    for start in range(0, batch.shape[0], chunk_size):
        part = batch[start : start + chunk_size]
        links = LinkTables.build(network, ue_xy, part, ground=ground, xp=NUMPY).faded(fading)
        out[start : start + len(part)] = links.sum_rate_bps()
    return out


class MoveScorer:
    """Mean-channel sum rates of each UAV's one-step moves with the others at chosen moves.

    Every UAV's K candidate positions (its position + each move in `moves_m`, clamped to
    [0, area]) are the candidates of one `CandidateScorer`, so the path losses are computed once;
    `rates(j, chosen)` then scores UAV j's K moves with UAV i ≠ j at its move `chosen[i]`:
    (M − 1 + K)·U work. What the `hill-climb` planner (UAVs one after another) and the `ego` v3
    move gains (the others in place) both ask.
    """

    def __init__(
        self,
        network: Network,
        ue_xy_m: ArrayLike,
        uav_xy_m: ArrayLike,
        moves_m: ArrayLike,
        area_m: tuple[float, float],
    ) -> None:
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        moves = np.asarray(moves_m, dtype=np.float64)
        self.n_uavs, self.n_moves = len(uav), len(moves)
        # (M, K, 2) where each move takes each UAV
        self.points_xy_m = np.clip(uav[:, None, :] + moves[None], 0.0, np.asarray(area_m))
        self._scorer = CandidateScorer(network, ue_xy_m, self.points_xy_m.reshape(-1, 2))

    def rates(self, j: int, chosen_moves: ArrayLike) -> FloatArray:
        """(K,) sum rates, bit/s, of UAV j's moves; `chosen_moves` (M,) the others' move index
        (entry j is ignored)."""
        chosen = np.asarray(chosen_moves, dtype=np.intp) + np.arange(self.n_uavs) * self.n_moves
        mine = np.arange(j * self.n_moves, (j + 1) * self.n_moves)
        return self._scorer.score_appended(np.delete(chosen, j), mine, layout_uavs=self.n_uavs)

    def rates_alone(self, stay: int) -> FloatArray:
        """(M, K) sum rates, bit/s: row j is `rates(j, [stay] * M)`, each UAV's moves with the
        others in place (the `ego` v3 and `ego-set` v2 move gains ask this every decision).
        Small fleets all at once (the same values to the bit, M²·U work: 0.12 against 0.21 ms
        for the paper's 4 UAVs / 500 UEs); larger ones by the fleet's two nearest UAVs per UE
        (M·K·U work, to ~1e-12; `python bench/fast_paths.py`)."""
        large = self.n_uavs**2 * self._scorer.links.n_ues > ALONE_NUMPY_MAX_WORK
        return self._scorer.rates_alone(self.n_moves, stay, large=large)


# `MoveScorer.rates_alone` of at most this many (UAV, UAV, UE) triples runs vectorised
ALONE_NUMPY_MAX_WORK = 100_000


# `score_appended` of at most this many (candidate, UE) pairs runs on numpy: a UAV's five moves
# over 1000 UEs take ~0.08 ms there, while the parallel kernel's thread wake-up costs 0.3–2 ms
# on a loaded 2-core machine (from ~50 candidates on, the kernel is faster)
APPENDED_NUMPY_MAX_WORK = 10_000


class CandidateScorer:
    """Scores many UAV configurations drawn from P fixed candidate positions on the mean channel.

    The per-(candidate, UE) path losses are computed once; scoring a configuration is then gathers,
    sums and one log per UE. Configurations are (K, M) integer indices into the candidates. UAVs
    are interchangeable here (mean channel, common altitude), so the order within a row is free.

    With numba installed `score` runs a compiled kernel (`uavctl.netmodel._kernels`) on a
    noise-normalised, block-permuted copy of the tables; otherwise, or with
    `UAVCTL_DISABLE_NUMBA=1`, the numpy path. Both give the same sum rates to ~1e-12 relative.
    """

    def __init__(self, network: Network, ue_xy_m: ArrayLike, candidates_xy_m: ArrayLike) -> None:
        self.network = network
        ue_xy = np.asarray(ue_xy_m, dtype=np.float64).reshape(-1, 2)
        self.candidates_xy_m = np.asarray(candidates_xy_m, dtype=np.float64).reshape(-1, 2)
        # the candidates as P UAVs of one configuration: the shared link tables, (U, P)
        self.links = LinkTables.build(network, ue_xy, self.candidates_xy_m, xp=NUMPY)
        links = self.links
        # (P, U) so that a gather over candidates yields rows contiguous in UEs
        self._rx_mw = np.ascontiguousarray(links.uav_rx_mw.T)
        self._eff_dist_m = np.ascontiguousarray(
            np.where(links.uav_eligible, links.uav_dist_m, np.inf).T
        )
        gbs_dist, gbs_rx = links.gbs_dist_m, links.gbs_rx_mw
        if gbs_dist.shape[1] > 0:
            nearest = np.argmin(gbs_dist, axis=1)
            self._gbs_dist_m = gbs_dist[np.arange(len(ue_xy)), nearest]
            self._gbs_serving_mw = gbs_rx[np.arange(len(ue_xy)), nearest]
        else:
            self._gbs_dist_m = np.full(len(ue_xy), np.inf)
            self._gbs_serving_mw = np.zeros(len(ue_xy))
        self._gbs_total_mw = gbs_rx.sum(axis=1)
        self._noise_mw = network.radio.noise_mw
        self._layouts: dict[tuple[int, bool], object] = {}

    # the scorer's tables, read by the torch scorer and the kernel layout
    @property
    def rx_mw_by_candidate(self) -> FloatArray:
        """(P, U) mean received power from each candidate position, mW."""
        return self._rx_mw

    @property
    def eligible_dist_m_by_candidate(self) -> FloatArray:
        """(P, U) horizontal distance where PL ≤ PL_max, inf where the UE is out of reach."""
        return self._eff_dist_m

    @property
    def nearest_gbs_dist_m(self) -> FloatArray:
        """(U,) distance to the nearest GBS (inf without GBSs)."""
        return self._gbs_dist_m

    @property
    def nearest_gbs_rx_mw(self) -> FloatArray:
        """(U,) power received from the nearest GBS (0 without GBSs)."""
        return self._gbs_serving_mw

    @property
    def gbs_total_rx_mw(self) -> FloatArray:
        """(U,) power received from all GBSs together."""
        return self._gbs_total_mw

    @property
    def noise_mw(self) -> float:
        return self._noise_mw

    @property
    def n_candidates(self) -> int:
        return self._rx_mw.shape[0]

    def kernel_layout(self, n_uavs: int, distinct: bool = False):  # -> _kernels.KernelLayout
        """Tables for the compiled kernels, for configurations of `n_uavs` (cached).

        `distinct`: only for rows that never repeat a candidate (tighter bound, longer blocks).
        """
        from uavctl.netmodel import _kernels

        key = (n_uavs, distinct)
        if key not in self._layouts:
            self._layouts[key] = _kernels.make_layout(
                self._rx_mw,
                self._eff_dist_m,
                self.links.gbs_dist_m,
                self.links.gbs_rx_mw,
                self._noise_mw,
                n_uavs,
                split=self.network.radio.spectrum == "split",
                distinct=distinct,
            )
        return self._layouts[key]

    def score(self, configs: ArrayLike, chunk_size: int = 4096) -> FloatArray:
        """Sum rate (bit/s) of each configuration row of candidate indices → (K,)."""
        from uavctl.netmodel import _kernels

        idx = np.asarray(configs, dtype=np.intp)
        if idx.ndim != 2:
            raise ValueError(f"configs must be (K, M) candidate indices, got shape {idx.shape}")
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_candidates):
            raise IndexError(f"candidate index out of range 0..{self.n_candidates - 1}")
        if _kernels.HAVE_NUMBA:
            return self._score_numba(idx, chunk_size)
        return self._score_numpy(idx, chunk_size)

    def score_appended(
        self,
        prefix: ArrayLike,
        candidates: ArrayLike,
        chunk_size: int = 64,
        layout_uavs: int | None = None,
    ) -> FloatArray:
        """Sum rate (bit/s) of each row [*prefix, c], c in `candidates` → (K,).

        A coordinate search's question (one UAV re-placed, the others fixed), answered with the
        prefix's tables formed once: (M − 1 + K)·U work instead of K·M·U, so a 64-UAV fleet over
        20 000 UEs re-places a UAV in ~10 ms. The values are `score`'s of those rows: to the bit
        on numpy, to ~1e-16 with the compiled kernel (numba). `layout_uavs` (≥ the row length):
        the fleet size the kernel's overflow bound is built for, so that a greedy build over
        growing prefixes reuses one layout (a bound for more UAVs holds for fewer).
        """
        from uavctl.netmodel import _kernels

        pre = np.asarray(prefix, dtype=np.intp).reshape(-1)
        cand = np.asarray(candidates, dtype=np.intp).reshape(-1)
        for name, idx in (("prefix", pre), ("candidates", cand)):
            if idx.size and (idx.min() < 0 or idx.max() >= self.n_candidates):
                raise IndexError(f"{name}: candidate index out of range 0..{self.n_candidates - 1}")
        if _kernels.HAVE_NUMBA and len(cand) * self.links.n_ues > APPENDED_NUMPY_MAX_WORK:
            return self._score_appended_numba(pre, cand, max(layout_uavs or 0, len(pre) + 1))
        return self._score_appended_numpy(pre, cand, chunk_size)

    def rates_alone(self, n_moves: int, stay: int, large: bool = False) -> FloatArray:
        """(M, K) `score_appended` of each UAV-major block's K candidates with the other blocks
        at candidate `stay` (see `MoveScorer.rates_alone`); `large`: by the fleet's first and
        second nearest UAV (M·K·U work, to ~1e-12 rather than to the bit)."""
        log_rates = each_alone_log_rate(
            self._rx_mw, self._eff_dist_m, self._gbs_dist_m, self._gbs_serving_mw,
            self._gbs_total_mw, self._noise_mw, self.network.radio.spectrum == "split",
            n_moves, stay, two_nearest=large,
        )  # fmt: skip
        return log_rates * (self.network.radio.bandwidth_hz / np.log(2.0))

    def _score_appended_numba(
        self, prefix: NDArray[np.intp], cand: NDArray[np.intp], layout_uavs: int
    ) -> FloatArray:
        from uavctl.netmodel import _kernels

        lay = self.kernel_layout(layout_uavs)
        out = np.empty(len(cand))
        _kernels.score_appended(
            lay.rx, lay.dist, lay.d0, lay.s0, lay.x1_0, lay.y1_0, lay.w0, lay.block_len,
            lay.split, np.ascontiguousarray(prefix, dtype=np.int64),
            np.ascontiguousarray(cand, dtype=np.int64), _kernels.default_tasks(), out,
        )  # fmt: skip
        return out * self.network.radio.bandwidth_hz

    def _score_appended_numpy(
        self, pre: NDArray[np.intp], cand: NDArray[np.intp], chunk_size: int = 64
    ) -> FloatArray:
        log_rates = appended_rows_log_rate(
            self._rx_mw, self._eff_dist_m, self._gbs_dist_m, self._gbs_serving_mw,
            self._gbs_total_mw, self._noise_mw, self.network.radio.spectrum == "split", pre,
            cand, chunk_size=chunk_size,
        )  # fmt: skip
        return log_rates * (self.network.radio.bandwidth_hz / np.log(2.0))

    def _score_numba(self, idx: NDArray[np.intp], chunk_size: int = 1 << 16) -> FloatArray:
        from uavctl.netmodel import _kernels

        lay = self.kernel_layout(idx.shape[1])
        out = np.empty(idx.shape[0])
        # chunks bound the index copy only; the kernel itself needs O(threads · U) scratch
        step = max(chunk_size, 1 << 16)
        n_tasks = _kernels.default_tasks()
        for start in range(0, idx.shape[0], step):
            part = np.ascontiguousarray(idx[start : start + step], dtype=np.int64)
            _kernels.score_rows(
                lay.rx, lay.dist, lay.d0, lay.s0, lay.x1_0, lay.y1_0, lay.w0,
                lay.block_len, lay.split, part, n_tasks, out[start : start + len(part)],
            )  # fmt: skip
        return out * self.network.radio.bandwidth_hz

    def _score_numpy(self, idx: NDArray[np.intp], chunk_size: int = 4096) -> FloatArray:
        out = np.empty(idx.shape[0])
        for start in range(0, idx.shape[0], chunk_size):
            out[start : start + chunk_size] = self._score_chunk(idx[start : start + chunk_size])
        return out

    def _score_chunk(self, idx: NDArray[np.intp]) -> FloatArray:
        log_rates = candidate_rows_log_rate(
            self._rx_mw, self._eff_dist_m, self._gbs_dist_m, self._gbs_serving_mw,
            self._gbs_total_mw, self._noise_mw, self.network.radio.spectrum == "split", idx,
        )  # fmt: skip
        return log_rates * (self.network.radio.bandwidth_hz / np.log(2.0))


def fading_gains(
    seed: int, instant: int, n_ue: int, n_bs: int, model: Literal["rayleigh", "none"] = "rayleigh"
) -> FloatArray | None:
    """Small-scale power gains h ~ Exp(1) per (UE, BS) at an instant, or None for `none`.

    Drawn from a generator keyed by (seed, instant), so every planner evaluated at instant t sees
    the same channel whatever it evaluated before. Rayleigh fading of the amplitude means an
    exponentially distributed power gain (numpy's `rayleigh` would return the amplitude).
    """
    if model == "none":
        return None
    if model != "rayleigh":
        raise ValueError(f"unknown fading model {model!r}; known: rayleigh, none")
    rng = np.random.default_rng([seed, instant, 0xFAD])
    return rng.exponential(1.0, size=(n_ue, n_bs))
