"""The batched network model on torch tensors: `sum_rate_batch` and candidate scoring.

Same definitions as `uavctl.netmodel.network` (association by nearest eligible BS, ties to the
GBS then the lower UAV index; shared or split spectrum; unserved UEs rate 0), written on torch so
that the exhaustive search can run on a GPU. The device is chosen at run time (`resolve_device`:
CUDA when present). In float64 the results equal the numpy path to ~1e-12 relative; float32 on a
GPU is ~1e-6 relative (enough to rank configurations, not to break exact ties the same way).

Pure numerics: no I/O. torch is imported lazily by the functions (the project depends on it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavctl.netmodel.channel import SPEED_OF_LIGHT_M_S, resolve_environment
from uavctl.netmodel.network import CandidateScorer, Network, ground_link_tables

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


def _a2g_path_loss_db(network: Network, height_m: Any, horizontal_m: Any) -> Any:
    """Torch twin of `channel.a2g_path_loss_db` (Al-Hourani: FSPL + LoS-weighted excess)."""
    torch = _torch()
    e = resolve_environment(network.radio.a2g)
    theta_deg = torch.rad2deg(torch.atan2(height_m, horizontal_m))
    p_los = 1.0 / (1.0 + e.a * torch.exp(-e.b * (theta_deg - e.a)))
    distance_m = torch.sqrt(height_m * height_m + horizontal_m * horizontal_m)
    fspl_db = 20.0 * torch.log10(
        4.0 * math.pi * network.radio.carrier_hz * distance_m / SPEED_OF_LIGHT_M_S
    )
    return fspl_db + p_los * e.eta_los_db + (1.0 - p_los) * e.eta_nlos_db


def _sinr_from_tables(
    network: Network, uav_dist: Any, uav_rx: Any, uav_ok: Any, gbs_dist: Any, gbs_rx: Any
) -> Any:
    """(K, U, M) UAV tables and (U, G) GBS tables → (K, U) linear SINR (0 when unserved)."""
    torch = _torch()
    radio = network.radio
    k = uav_dist.shape[0]
    eff = torch.where(uav_ok, uav_dist, torch.full_like(uav_dist, math.inf))
    g_dist = gbs_dist.expand(k, *gbs_dist.shape)
    g_rx = gbs_rx.expand(k, *gbs_rx.shape)
    # GBSs first so that argmin's first-index rule breaks ties to the GBS (as numpy does)
    all_dist = torch.cat([g_dist, eff], dim=-1)
    all_rx = torch.cat([g_rx, uav_rx], dim=-1)
    n_gbs = gbs_dist.shape[-1]
    best_dist, pick = torch.min(all_dist, dim=-1)
    serving = torch.gather(all_rx, -1, pick[..., None])[..., 0]
    if radio.spectrum == "shared":
        interference = all_rx.sum(-1) - serving
    else:
        interference = torch.where(pick >= n_gbs, uav_rx.sum(-1), g_rx.sum(-1)) - serving
    interference = torch.clamp(interference, min=0.0)
    sinr = serving / (radio.noise_mw + interference)
    return torch.where(torch.isfinite(best_dist), sinr, torch.zeros_like(sinr))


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
    dev = resolve_device(device)
    dt = dtype or torch.float64
    radio = network.radio
    ue = torch.as_tensor(np.asarray(ue_xy_m, dtype=np.float64).reshape(-1, 2), device=dev, dtype=dt)
    batch_np = np.asarray(uav_pos_batch_m, dtype=np.float64)
    n_uav = batch_np.shape[1]
    # ground tables are configuration-independent: the numpy ones, moved once
    g_dist_np, g_rx_np = ground_link_tables(network, np.asarray(ue_xy_m, float).reshape(-1, 2))
    if fading is not None:
        g_rx_np = g_rx_np * fading[:, n_uav:]
    g_dist = torch.as_tensor(g_dist_np, device=dev, dtype=dt)
    g_rx = torch.as_tensor(g_rx_np, device=dev, dtype=dt)
    fad = None if fading is None else torch.as_tensor(fading[:, :n_uav], device=dev, dtype=dt)
    out = np.empty(batch_np.shape[0])
    for start in range(0, batch_np.shape[0], chunk_size):
        part = torch.as_tensor(batch_np[start : start + chunk_size], device=dev, dtype=dt)
        xy = part[..., :2]
        if part.shape[-1] == 3:
            h = part[..., 2]
        else:
            h = torch.full_like(xy[..., 0], network.uav_height_m)
        diff = ue[None, :, None, :] - xy[:, None, :, :]  # (K, U, M, 2)
        dist = torch.sqrt((diff * diff).sum(-1))
        pl_db = _a2g_path_loss_db(network, h[:, None, :].expand_as(dist), dist)
        rx = torch.pow(10.0, (radio.uav_tx_dbm - pl_db) / 10.0)
        if fad is not None:
            rx = rx * fad
        sinr = _sinr_from_tables(network, dist, rx, pl_db <= radio.pl_max_db, g_dist, g_rx)
        rates = radio.bandwidth_hz * torch.log2(1.0 + sinr).sum(-1)
        out[start : start + len(part)] = rates.cpu().numpy()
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
        self._rx = torch.as_tensor(scorer._rx_mw, **kw)  # (P, U)
        self._dist = torch.as_tensor(scorer._eff_dist_m, **kw)  # (P, U), inf = not eligible
        self._gbs_dist = torch.as_tensor(scorer._gbs_dist_m, **kw)  # (U,) nearest GBS
        self._gbs_serving = torch.as_tensor(scorer._gbs_serving_mw, **kw)
        self._gbs_total = torch.as_tensor(scorer._gbs_total_mw, **kw)
        self._noise_mw = float(scorer._noise_mw)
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

    def _score_chunk(self, idx: Any) -> Any:
        torch = _torch()
        n_uav = idx.shape[1]
        n_ue = self._rx.shape[1]
        if n_uav == 0:
            rx = torch.zeros((len(idx), 0, n_ue), device=self.device, dtype=self.dtype)
            dist = torch.full_like(rx, math.inf)
        else:
            rx = self._rx[idx]  # (K, M, U)
            dist = self._dist[idx]
        total_uav = rx.sum(1)
        if n_uav:
            # first minimum = lower UAV index on ties, as the sequential strict `<` of numpy
            best_dist, j = torch.min(dist, dim=1)
            best_rx = torch.gather(rx, 1, j[:, None, :])[:, 0, :]
        else:
            best_dist = torch.full((len(idx), n_ue), math.inf, device=self.device, dtype=self.dtype)
            best_rx = torch.zeros_like(best_dist)
        uav_serves = best_dist < self._gbs_dist  # strict: ties go to the GBS
        serving = torch.where(uav_serves, best_rx, self._gbs_serving)
        if self.network.radio.spectrum == "shared":
            interference = total_uav + self._gbs_total - serving
        else:
            interference = torch.where(uav_serves, total_uav, self._gbs_total) - serving
        interference = torch.clamp(interference, min=0.0) + self._noise_mw
        bits = torch.log1p(serving / interference).sum(1)
        return bits * (self.network.radio.bandwidth_hz / math.log(2.0))
