"""The batched network model on torch tensors: `sum_rate_batch` and candidate scoring.

`sum_rate_batch` is the shared link physics (`uavctl.netmodel.links.LinkTables`, the same code
as the numpy path) run on torch tensors, so that the exhaustive search can run on a GPU. The
device is chosen at run time (`resolve_device`: CUDA when present). In float64 the results
equal the numpy path to ~1e-12 relative; float32 on a GPU is ~1e-6 relative (enough to rank
configurations, not to break exact ties the same way).

Pure numerics: no I/O. torch is imported lazily by the functions (the project depends on it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavctl.netmodel._xp import torch_namespace
from uavctl.netmodel.links import (
    LinkTables,
    appended_rows_log_rate,
    candidate_rows_log_rate,
    ground_tables,
)
from uavctl.netmodel.network import CandidateScorer, Network

FloatArray = NDArray[np.float64]


def _torch() -> Any:
    import torch

    return torch


def resolve_device(device: str | Any = "auto") -> Any:
    """`auto` → CUDA when available, else CPU; any torch device string passes through."""
    torch = _torch()
    if isinstance(device, torch.device):
        return device
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def sum_rate_batch(
    network: Network,
    ue_xy_m: ArrayLike,
    uav_pos_batch_m: ArrayLike,
    fading: FloatArray | None = None,
    *,
    device: str | Any = "auto",
    dtype: Any = None,
    chunk_size: int = 4096,
) -> FloatArray:
    """Torch twin of `network.sum_rate_batch`: (K, M, 2|3) configurations → (K,) bit/s (numpy)."""
    torch = _torch()
    xp = torch_namespace()
    dev = resolve_device(device)
    dt = dtype or torch.float64
    ue = torch.as_tensor(np.asarray(ue_xy_m, dtype=np.float64).reshape(-1, 2), device=dev, dtype=dt)
    batch_np = np.asarray(uav_pos_batch_m, dtype=np.float64)
    ground = ground_tables(network, ue, xp=xp)  # configuration-independent: once
    fad = None if fading is None else torch.as_tensor(fading, device=dev, dtype=dt)
    out = np.empty(batch_np.shape[0])
    for start in range(0, batch_np.shape[0], chunk_size):
        part = torch.as_tensor(batch_np[start : start + chunk_size], device=dev, dtype=dt)
        links = LinkTables.build(network, ue, part, ground=ground, xp=xp).faded(fad)
        out[start : start + len(part)] = links.sum_rate_bps().cpu().numpy()
    return out


class TorchCandidateScorer:
    """`CandidateScorer` on torch: the same per-(candidate, UE) tables, scored on `device`.

    Built from a numpy `CandidateScorer` (its tables are the numpy ones, moved once), so both see
    identical inputs; `score` takes (K, M) candidate indices and returns (K,) bit/s as numpy.
    Has `n_candidates`, `network` and `score`, which is what `_search_scorer` and `local_search`
    use, so the exhaustive enumeration can run on a GPU.
    """

    def __init__(
        self, scorer: CandidateScorer, device: str | Any = "auto", dtype: Any = None
    ) -> None:
        torch = _torch()
        self.network = scorer.network
        self.device = resolve_device(device)
        self.dtype = dtype or torch.float64
        kw = {"device": self.device, "dtype": self.dtype}
        self._rx = torch.as_tensor(scorer.rx_mw_by_candidate, **kw)  # (P, U)
        # (P, U), inf = not eligible
        self._dist = torch.as_tensor(scorer.eligible_dist_m_by_candidate, **kw)
        self._gbs_dist = torch.as_tensor(scorer.nearest_gbs_dist_m, **kw)  # (U,) nearest GBS
        self._gbs_serving = torch.as_tensor(scorer.nearest_gbs_rx_mw, **kw)
        self._gbs_total = torch.as_tensor(scorer.gbs_total_rx_mw, **kw)
        self._noise_mw = float(scorer.noise_mw)
        self.candidates_xy_m = scorer.candidates_xy_m

    @classmethod
    def build(
        cls,
        network: Network,
        ue_xy_m: ArrayLike,
        candidates_xy_m: ArrayLike,
        device: str | Any = "auto",
        dtype: Any = None,
    ) -> TorchCandidateScorer:
        return cls(CandidateScorer(network, ue_xy_m, candidates_xy_m), device, dtype)

    @property
    def n_candidates(self) -> int:
        return int(self._rx.shape[0])

    def score(self, configs: ArrayLike, chunk_size: int = 8192) -> FloatArray:
        """Sum rate (bit/s) of each configuration row of candidate indices → (K,)."""
        torch = _torch()
        idx_np = np.asarray(configs, dtype=np.int64)
        if idx_np.ndim != 2:
            raise ValueError(f"configs must be (K, M) candidate indices, got shape {idx_np.shape}")
        if idx_np.size and (idx_np.min() < 0 or idx_np.max() >= self.n_candidates):
            raise IndexError(f"candidate index out of range 0..{self.n_candidates - 1}")
        out = np.empty(idx_np.shape[0])
        for start in range(0, idx_np.shape[0], chunk_size):
            idx = torch.as_tensor(idx_np[start : start + chunk_size], device=self.device)
            out[start : start + len(idx)] = self._score_chunk(idx).cpu().numpy()
        return out

    def score_appended(
        self, prefix: ArrayLike, candidates: ArrayLike, layout_uavs: int | None = None
    ) -> FloatArray:
        """`CandidateScorer.score_appended` on torch: rows [*prefix, c] → (K,) bit/s
        (`layout_uavs` is for the compiled numpy kernel only; accepted and unused here)."""
        torch = _torch()
        pre = torch.as_tensor(np.asarray(prefix, dtype=np.int64).reshape(-1), device=self.device)
        cand = torch.as_tensor(
            np.asarray(candidates, dtype=np.int64).reshape(-1), device=self.device
        )
        log_rates = appended_rows_log_rate(
            self._rx, self._dist, self._gbs_dist, self._gbs_serving, self._gbs_total,
            self._noise_mw, self.network.radio.spectrum == "split", pre, cand, torch_namespace(),
        )  # fmt: skip
        return (log_rates * (self.network.radio.bandwidth_hz / math.log(2.0))).cpu().numpy()

    def _score_chunk(self, idx: Any) -> Any:
        # the numpy scorer's formula (`links.candidate_rows_log_rate`), on torch
        log_rates = candidate_rows_log_rate(
            self._rx, self._dist, self._gbs_dist, self._gbs_serving, self._gbs_total,
            self._noise_mw, self.network.radio.spectrum == "split", idx, torch_namespace(),
        )  # fmt: skip
        return log_rates * (self.network.radio.bandwidth_hz / math.log(2.0))
