"""The rate physics, once: per-link tables between UEs and base stations, and the SINR rule.

`LinkTables` holds, for U UEs and the M UAVs and G ground base stations (GBSs), the horizontal
distance, the mean received power and (UAVs) the PL ≤ PL_max eligibility of every link, batched
over any leading axes (…): (…, U, M) for the UAVs, (…, U, G) or (U, G) for the GBSs. It is
updated in place when one UAV moves (`move_uav`: one column) or the UEs move (`set_ues`), and
gives association, SINR and rates (`association_sinr`, `rates_bps`, `sum_rate_bps`).

Every user of the rate model goes through here: `network.evaluate` / `sum_rate_batch`, the
torch path (`torch_eval`), the candidate tables the compiled kernels are laid out from
(`CandidateScorer`), and the training environment. The same code runs on numpy or torch through
an array namespace `xp` (`uavctl.netmodel._xp`), inferred from the inputs or passed in.

With numba, numpy float64 tables take compiled paths (`uav_links`, `association_sinr`, and
`LinkTables` recomputing only the rows a UAV moved in and only their sum rates); they do the array
code's operations in its order and give its bits (`*_reference` keeps the array code).

Association (the paper's C1–C3 with PL_max): each UE is served by the nearest, in horizontal
distance, of all GBSs and the UAVs whose mean A2G path loss to it is ≤ PL_max; ties go to the GBS,
then to the lower UAV index. Without GBSs a UE out of every UAV's reach is unserved (serving index
−1, SINR 0, rate 0). Base-station index order: UAVs 0..M−1, then GBSs M..M+G−1.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from uavctl.netmodel._kernels import HAVE_NUMBA
from uavctl.netmodel._xp import NUMPY, NumpyNamespace, TorchNamespace, namespace_of
from uavctl.netmodel.channel import a2g_path_loss_db, dbm_to_mw, ground_path_loss_db

if TYPE_CHECKING:
    from uavctl.netmodel.network import Network, RadioConfig

Namespace = NumpyNamespace | TorchNamespace
Array = Any  # a numpy array or a torch tensor, per `xp`


def horizontal_distance_m(ue_xy_m: Array, bs_xy_m: Array, xp: Namespace = NUMPY) -> Array:
    """(…, U, 2) UEs and (…, B, 2) base stations → (…, U, B) horizontal distances."""
    # per coordinate: the same sums as reducing (…, U, B, 2) over its last axis, bit for bit,
    # without the slow reduction over an axis of two
    dx = ue_xy_m[..., :, None, 0] - bs_xy_m[..., None, :, 0]
    dy = ue_xy_m[..., :, None, 1] - bs_xy_m[..., None, :, 1]
    return xp.sqrt(dx * dx + dy * dy)


def split_uav_positions(
    uav_pos_m: Array, default_height_m: float, xp: Namespace = NUMPY
) -> tuple[Array, Array]:
    """(…, M, 2) at the common altitude or (…, M, 3) with own heights → (…, M, 2), (…, M)."""
    if uav_pos_m.shape[-1] == 3:
        return uav_pos_m[..., :2], uav_pos_m[..., 2]
    if uav_pos_m.shape[-1] != 2:
        raise ValueError(
            f"UAV positions must end in 2 (x, y) or 3 (x, y, z), got {tuple(uav_pos_m.shape)}"
        )
    return uav_pos_m, xp.full_like(uav_pos_m[..., 0], default_height_m)


def uav_links(
    radio: RadioConfig, ue_xy_m: Array, uav_xy_m: Array, uav_height_m: Array, xp: Namespace
) -> tuple[Array, Array, Array]:
    """(…, U, M) horizontal distance, mean received power (mW) and PL ≤ PL_max eligibility."""
    if xp is NUMPY and _links_kernels is not None and FAST_LINKS:
        if getattr(ue_xy_m, "ndim", 0) == 2 and getattr(uav_xy_m, "ndim", 0) == 2:
            # one unbatched configuration (a `CandidateScorer`'s): the batched kernels on B = 1
            fast = _uav_links_compiled(
                radio, ue_xy_m[None], uav_xy_m[None], np.asarray(uav_height_m)[None]
            )
            if fast is not None:
                dist, rx, ok = fast
                return dist[0], rx[0], ok[0]
        fast = _uav_links_compiled(radio, ue_xy_m, uav_xy_m, uav_height_m)
        if fast is not None:
            return fast
    return uav_links_reference(radio, ue_xy_m, uav_xy_m, uav_height_m, xp)


def uav_links_reference(
    radio: RadioConfig, ue_xy_m: Array, uav_xy_m: Array, uav_height_m: Array, xp: Namespace
) -> tuple[Array, Array, Array]:
    """`uav_links` as array code on any namespace: the reference."""
    dist_m = horizontal_distance_m(ue_xy_m, uav_xy_m, xp)
    pl_db = a2g_path_loss_db(uav_height_m[..., None, :], dist_m, radio.a2g, radio.carrier_hz, xp=xp)
    return dist_m, dbm_to_mw(radio.uav_tx_dbm - pl_db, xp=xp), pl_db <= radio.pl_max_db


def ground_links(
    radio: RadioConfig, ue_xy_m: Array, gbs_xy_m: Array, xp: Namespace
) -> tuple[Array, Array]:
    """(…, U, G) horizontal distance to each GBS and mean received power from it (mW)."""
    dist_m = horizontal_distance_m(ue_xy_m, gbs_xy_m, xp)
    rx_mw = dbm_to_mw(radio.gbs_tx_dbm - ground_path_loss_db(dist_m, radio.ground, xp=xp), xp=xp)
    return dist_m, rx_mw


def association_sinr(
    radio: RadioConfig,
    uav_dist_m: Array,
    uav_rx_mw: Array,
    uav_eligible: Array,
    gbs_dist_m: Array,
    gbs_rx_mw: Array,
    xp: Namespace = NUMPY,
) -> tuple[Array, Array]:
    """Serving BS index (…, U) and linear SINR (…, U) from (…, U, M) and (…, U, G) tables.

    On numpy float64 tables with numba this is one compiled pass per UE (`_association_kernel`)
    with the same operations in the same order as `association_sinr_reference`: bit-identical.
    """
    if xp is NUMPY and _association_kernel is not None and FAST_LINKS:
        fast = _association_sinr_compiled(
            radio, uav_dist_m, uav_rx_mw, uav_eligible, gbs_dist_m, gbs_rx_mw
        )
        if fast is not None:
            return fast
    return association_sinr_reference(
        radio, uav_dist_m, uav_rx_mw, uav_eligible, gbs_dist_m, gbs_rx_mw, xp
    )


def association_sinr_reference(
    radio: RadioConfig,
    uav_dist_m: Array,
    uav_rx_mw: Array,
    uav_eligible: Array,
    gbs_dist_m: Array,
    gbs_rx_mw: Array,
    xp: Namespace = NUMPY,
) -> tuple[Array, Array]:
    """`association_sinr` as array code on any namespace (numpy or torch): the reference."""
    n_uav = uav_dist_m.shape[-1]
    eff_dist = xp.where(uav_eligible, uav_dist_m, xp.inf)
    lead = tuple(eff_dist.shape[:-1])
    gbs_dist_m = xp.broadcast_to(gbs_dist_m, (*lead, gbs_dist_m.shape[-1]))
    gbs_rx_mw = xp.broadcast_to(gbs_rx_mw, (*lead, gbs_rx_mw.shape[-1]))
    # GBSs first in the concatenation so that argmin's first-index rule breaks ties to the GBS
    all_dist = xp.concat([gbs_dist_m, eff_dist], axis=-1)
    all_rx = xp.concat([gbs_rx_mw, uav_rx_mw], axis=-1)
    n_gbs = gbs_dist_m.shape[-1]
    if n_gbs + n_uav == 0:  # no base station at all: nobody is served
        zeros = xp.sum(all_dist, axis=-1)  # a sum over no base station: (…, U) zeros
        return xp.to_int64(zeros - 1.0), zeros
    pick = xp.argmin(all_dist, axis=-1)
    serving_rx = xp.take_along_axis(all_rx, pick[..., None], axis=-1)[..., 0]
    uav_serves = pick >= n_gbs
    if radio.spectrum == "shared":
        interference = xp.sum(all_rx, axis=-1) - serving_rx
    else:
        uav_total = xp.sum(uav_rx_mw, axis=-1)
        gbs_total = xp.sum(gbs_rx_mw, axis=-1)
        interference = xp.where(uav_serves, uav_total, gbs_total) - serving_rx
    interference = xp.maximum(interference, 0.0)  # round-off when one BS carries all power
    sinr = serving_rx / (radio.noise_mw + interference)
    serving = xp.where(uav_serves, pick - n_gbs, pick + n_uav)
    # without GBSs a UE out of every UAV's reach has no server: rate 0, serving index −1
    served = xp.isfinite(xp.min(all_dist, axis=-1))
    # (numpy: skip the selects in the usual all-served case; torch: no host sync on a GPU)
    if xp is not NUMPY or not served.all():
        sinr = xp.where(served, sinr, 0.0)
        serving = xp.where(served, serving, -1)
    return xp.to_int64(serving), sinr


# --- the compiled association (numba, optional) ---------------------------------------------------
# FAST_LINKS = False forces the array code of `uav_links`, `association_sinr` and the row-wise
# `LinkTables` updates (tests/test_fast_paths.py compares the two, bit for bit).
FAST_LINKS = True

if HAVE_NUMBA:
    from numba import njit


def _association_sinr_compiled(
    radio: RadioConfig,
    uav_dist_m: np.ndarray,
    uav_rx_mw: np.ndarray,
    uav_eligible: np.ndarray,
    gbs_dist_m: np.ndarray,
    gbs_rx_mw: np.ndarray,
    rows: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The kernel on (B, U, ·) views of the tables; None where it does not apply.

    `rows`: only these rows of the flattened leading axes (B) → (len(rows), U) results."""
    arrays = (uav_dist_m, uav_rx_mw, gbs_dist_m, gbs_rx_mw)
    if not all(isinstance(a, np.ndarray) and a.dtype == np.float64 for a in arrays):
        return None
    if not isinstance(uav_eligible, np.ndarray) or uav_eligible.dtype != np.bool_:
        return None
    shape = uav_dist_m.shape
    n_ue, n_uav = shape[-2], shape[-1]
    n_gbs = gbs_dist_m.shape[-1]
    if n_uav + n_gbs == 0 or n_uav + n_gbs > 128 or uav_rx_mw.shape != shape:
        return None  # beyond one pairwise block numpy's summation order is not mirrored
    if uav_eligible.shape != shape or gbs_rx_mw.shape != gbs_dist_m.shape:
        return None
    if radio.spectrum != "shared" and (
        (n_uav > 1 and uav_rx_mw.strides[-1] != 8) or (n_gbs > 1 and gbs_rx_mw.strides[-1] != 8)
    ):
        return None  # numpy sums a strided axis in another order
    lead = shape[:-2]
    n_batch = 1
    for n in lead:
        n_batch *= int(n)
    # ground tables: the batch's own (…, U, G) or one (U, G) / (1…, U, G) for all rows
    if gbs_dist_m.shape[:-2] == lead:
        g_dist = gbs_dist_m.reshape(n_batch, n_ue, n_gbs)
        g_rx = gbs_rx_mw.reshape(n_batch, n_ue, n_gbs)
    elif gbs_dist_m.shape[-2] == n_ue and all(n == 1 for n in gbs_dist_m.shape[:-2]):
        g_dist = gbs_dist_m.reshape(1, n_ue, n_gbs)
        g_rx = gbs_rx_mw.reshape(1, n_ue, n_gbs)
    else:
        return None
    selected = np.arange(n_batch, dtype=np.int64) if rows is None else rows
    serving = np.empty((len(selected), n_ue), dtype=np.int64)
    sinr = np.empty((len(selected), n_ue))
    _association_kernel(
        uav_dist_m.reshape(n_batch, n_ue, n_uav),
        uav_rx_mw.reshape(n_batch, n_ue, n_uav),
        uav_eligible.reshape(n_batch, n_ue, n_uav),
        g_dist,
        g_rx,
        float(radio.noise_mw),
        radio.spectrum == "shared",
        selected,
        serving,
        sinr,
    )
    if rows is not None:
        return serving, sinr
    return serving.reshape(*lead, n_ue), sinr.reshape(*lead, n_ue)


if HAVE_NUMBA:

    @njit(cache=True, inline="always")
    def _pairwise_sum(buf, start, n):  # pragma: no cover - compiled
        """numpy's pairwise summation of buf[start:start + n], n ≤ 128 (one block): what
        `np.sum` does along a contiguous axis, bit for bit (sequential below 8 terms)."""
        if n < 8:
            res = -0.0
            for i in range(n):
                res += buf[start + i]
            return res
        r0, r1, r2, r3 = buf[start], buf[start + 1], buf[start + 2], buf[start + 3]
        r4, r5, r6, r7 = buf[start + 4], buf[start + 5], buf[start + 6], buf[start + 7]
        i = 8
        while i < n - n % 8:
            r0 += buf[start + i]
            r1 += buf[start + i + 1]
            r2 += buf[start + i + 2]
            r3 += buf[start + i + 3]
            r4 += buf[start + i + 4]
            r5 += buf[start + i + 5]
            r6 += buf[start + i + 6]
            r7 += buf[start + i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += buf[start + i]
            i += 1
        return res

    @njit(cache=True)
    def _association_kernel(uav_dist, uav_rx, uav_ok, gbs_dist, gbs_rx, noise_mw, shared, rows,
                            serving, sinr):  # fmt: skip  # pragma: no cover - compiled
        """`association_sinr_reference` per UE: the nearest of (GBSs, eligible UAVs), first
        index on ties (argmin); power totals summed in numpy's order over (GBSs, UAVs) as
        concatenated; no fastmath, so every operation rounds as numpy's does."""
        n_u, n_m = uav_dist.shape[1], uav_dist.shape[2]
        n_g = gbs_dist.shape[2]
        per_row_ground = gbs_dist.shape[0] > 1
        buf = np.empty(n_g + n_m)
        for i in range(rows.shape[0]):
            b = rows[i]
            bg = b if per_row_ground else 0
            for u in range(n_u):
                best = np.inf
                pick = 0
                for g in range(n_g):
                    d = gbs_dist[bg, u, g]
                    buf[g] = gbs_rx[bg, u, g]
                    if g == 0 or d < best:
                        best = d
                        pick = g
                for j in range(n_m):
                    d = uav_dist[b, u, j] if uav_ok[b, u, j] else np.inf
                    buf[n_g + j] = uav_rx[b, u, j]
                    if n_g + j == 0 or d < best:
                        best = d
                        pick = n_g + j
                rx_pick = buf[pick]
                uav_serves = pick >= n_g
                if shared:
                    interference = _pairwise_sum(buf, 0, n_g + n_m) - rx_pick
                elif uav_serves:
                    interference = _pairwise_sum(buf, n_g, n_m) - rx_pick
                else:
                    interference = _pairwise_sum(buf, 0, n_g) - rx_pick
                if interference < 0.0:  # round-off when one BS carries all power
                    interference = 0.0
                if np.isfinite(best):
                    sinr[i, u] = rx_pick / (noise_mw + interference)
                    serving[i, u] = pick - n_g if uav_serves else pick + n_m
                else:  # without GBSs: out of every UAV's reach, no server
                    sinr[i, u] = 0.0
                    serving[i, u] = -1

else:  # pragma: no cover - without numba the array code runs
    _association_kernel = None  # type: ignore[assignment]


def _uav_links_compiled(
    radio: RadioConfig, ue_xy_m: Array, uav_xy_m: Array, uav_height_m: Array
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """`uav_links_reference` with the arithmetic between its transcendental functions compiled.

    The transcendental ufuncs (arctan2, exp, log10, power: numpy's SIMD versions may round
    otherwise than libm) stay numpy calls on arrays of the same shapes as in the reference; the
    compiled parts are + − × ÷ √ and comparisons, correctly rounded in both, in the reference's
    order: bit-identical. None where the shapes are not (B, U, 2), (B, M, 2), (B, M)."""
    arrays = (ue_xy_m, uav_xy_m, uav_height_m)
    if not all(isinstance(a, np.ndarray) and a.dtype == np.float64 for a in arrays):
        return None
    if ue_xy_m.ndim != 3 or uav_xy_m.ndim != 3 or uav_height_m.ndim != 2:
        return None
    n_b = ue_xy_m.shape[0]
    if uav_xy_m.shape[0] != n_b or uav_height_m.shape != uav_xy_m.shape[:2]:
        return None
    if ue_xy_m.shape[2] != 2 or uav_xy_m.shape[2] != 2:
        return None
    from uavctl.netmodel.channel import SPEED_OF_LIGHT_M_S, resolve_environment

    env = resolve_environment(radio.a2g)
    distance_kernel, elevation_kernel, loss_kernel, power_kernel = _links_kernels
    h = uav_height_m[:, None, :]
    dist_m = distance_kernel(ue_xy_m, uav_xy_m)
    arg = elevation_kernel(np.arctan2(h, dist_m), env.a, -env.b)
    p_los, fspl_arg = loss_kernel(np.exp(arg), dist_m, uav_height_m, env.a,
                                  4.0 * np.pi * radio.carrier_hz, SPEED_OF_LIGHT_M_S)  # fmt: skip
    exponent, eligible = power_kernel(
        np.log10(fspl_arg), p_los, env.eta_los_db, env.eta_nlos_db, radio.uav_tx_dbm,
        radio.pl_max_db,
    )  # fmt: skip
    return dist_m, np.power(10.0, exponent), eligible


if HAVE_NUMBA:

    @njit(cache=True)
    def _distance_kernel(ue, bs):  # pragma: no cover - compiled
        """horizontal_distance_m: √(dx·dx + dy·dy) per (b, u, m)."""
        n_b, n_u, n_m = ue.shape[0], ue.shape[1], bs.shape[1]
        out = np.empty((n_b, n_u, n_m))
        for b in range(n_b):
            for u in range(n_u):
                for m in range(n_m):
                    dx = ue[b, u, 0] - bs[b, m, 0]
                    dy = ue[b, u, 1] - bs[b, m, 1]
                    out[b, u, m] = np.sqrt(dx * dx + dy * dy)
        return out

    @njit(cache=True)
    def _elevation_kernel(theta_rad, a, minus_b):  # pragma: no cover - compiled
        """−b·(degrees(θ) − a), the exponent of P_LoS (np.degrees is θ·(180/π))."""
        out = np.empty_like(theta_rad)
        flat_in, flat_out = theta_rad.reshape(-1), out.reshape(-1)
        to_deg = 180.0 / np.pi
        for i in range(flat_in.size):
            flat_out[i] = minus_b * (flat_in[i] * to_deg - a)
        return out

    @njit(cache=True)
    def _loss_kernel(exp_arg, dist, height, a, four_pi_f, c):  # pragma: no cover - compiled
        """P_LoS = 1/(1 + a·e) and the FSPL argument 4πf·√(h² + r²)/c per link."""
        n_b, n_u, n_m = dist.shape
        p_los = np.empty_like(dist)
        fspl_arg = np.empty_like(dist)
        for b in range(n_b):
            for m in range(n_m):
                hh = height[b, m] * height[b, m]
                for u in range(n_u):
                    r = dist[b, u, m]
                    p_los[b, u, m] = 1.0 / (1.0 + a * exp_arg[b, u, m])
                    fspl_arg[b, u, m] = four_pi_f * np.sqrt(hh + r * r) / c
        return p_los, fspl_arg

    @njit(cache=True)
    def _power_kernel(log10_arg, p_los, eta_los, eta_nlos, tx_dbm, pl_max_db):  # pragma: no cover
        """PL = 20·log10(…) + P·η_LoS + (1 − P)·η_NLoS → ((tx − PL)/10, PL ≤ PL_max)."""
        exponent = np.empty_like(p_los)
        eligible = np.empty(p_los.shape, dtype=np.bool_)
        fl, fp = log10_arg.reshape(-1), p_los.reshape(-1)
        fe, fo = exponent.reshape(-1), eligible.reshape(-1)
        for i in range(fl.size):
            p = fp[i]
            pl = 20.0 * fl[i] + (p * eta_los + (1.0 - p) * eta_nlos)
            fo[i] = pl <= pl_max_db
            fe[i] = (tx_dbm - pl) / 10.0
        return exponent, eligible

    _links_kernels = (_distance_kernel, _elevation_kernel, _loss_kernel, _power_kernel)
else:  # pragma: no cover
    _links_kernels = None  # type: ignore[assignment]


class LinkTables:
    """Link tables of U UEs against M UAVs and G GBSs, batched over leading axes (…).

    Attributes (arrays of `xp`, numpy or torch): `ue_xy_m` (…, U, 2), `uav_xy_m` (…, M, 2),
    `uav_height_m` (…, M), `uav_dist_m` / `uav_rx_mw` / `uav_eligible` (…, U, M), `gbs_dist_m` /
    `gbs_rx_mw` (…, U, G) or (U, G) when the UEs are shared by the whole batch.

    The tables change only through `move_uav` and `set_ues` (write into them elsewhere and the
    per-row sum rates that `sum_rate_bps` keeps on the compiled path go stale).
    """

    def __init__(
        self,
        network: Network,
        ue_xy_m: Array,
        uav_xy_m: Array,
        uav_height_m: Array,
        uav_dist_m: Array,
        uav_rx_mw: Array,
        uav_eligible: Array,
        gbs_dist_m: Array,
        gbs_rx_mw: Array,
        xp: Namespace = NUMPY,
    ) -> None:
        self.network = network
        self.xp = xp
        self.ue_xy_m = ue_xy_m
        self.uav_xy_m = uav_xy_m
        self.uav_height_m = uav_height_m
        self.uav_dist_m = uav_dist_m
        self.uav_rx_mw = uav_rx_mw
        self.uav_eligible = uav_eligible
        self.gbs_dist_m = gbs_dist_m
        self.gbs_rx_mw = gbs_rx_mw
        self._own_positions = False  # uav_xy_m may be the caller's array until the first move
        self.fading: Array | None = None  # (U, M+G) power gains applied by `faded`, if any
        # numpy (B, U, M) tables: sum rate per row, and the rows a move changed since (the
        # compiled path recomputes only those); keyed on the tables' identity
        self._rate_rows: np.ndarray | None = None
        self._stale_rows: np.ndarray | None = None
        self._rate_key: tuple[int, ...] = ()
        # where each UAV column was computed (the caller may move `uav_xy_m` before `move_uav`)
        self._column_xy: np.ndarray | None = None
        self._column_h: np.ndarray | None = None
        if isinstance(uav_xy_m, np.ndarray) and uav_xy_m.ndim == 3:
            self._column_xy = np.array(uav_xy_m, dtype=np.float64)
            self._column_h = np.array(np.broadcast_to(uav_height_m, uav_xy_m.shape[:2]), np.float64)

    @classmethod
    def build(
        cls,
        network: Network,
        ue_xy_m: Array,
        uav_pos_m: Array,
        *,
        ground: tuple[Array, Array] | None = None,
        xp: Namespace | None = None,
        dtype: Any = None,
        device: Any = None,
    ) -> LinkTables:
        """Tables for UEs (…, U, 2) and UAVs (…, M, 2|3); numpy unless given tensors or `xp`.

        `ground`: the (dist, rx) GBS tables of these UEs when already known (`ground_tables`).
        """
        xp = xp or namespace_of(ue_xy_m, uav_pos_m)
        ue = xp.asarray(ue_xy_m, dtype=dtype, device=device)
        if ue.ndim == 1:
            ue = ue.reshape(-1, 2)
        pos = xp.asarray(uav_pos_m, dtype=dtype, device=device)
        uav_xy, uav_h = split_uav_positions(pos, network.uav_height_m, xp)
        dist, rx, ok = uav_links(network.radio, ue, uav_xy, uav_h, xp)
        if ground is None:
            ground = ground_tables(network, ue, xp=xp)
        return cls(network, ue, uav_xy, uav_h, dist, rx, ok, *ground, xp=xp)

    @property
    def n_ues(self) -> int:
        return int(self.uav_dist_m.shape[-2])

    @property
    def n_uavs(self) -> int:
        return int(self.uav_dist_m.shape[-1])

    @property
    def n_gbs(self) -> int:
        return int(self.gbs_dist_m.shape[-1])

    def move_uav(self, j: int, pos_m: Array) -> None:
        """UAV j moved to (…, 2) at the common altitude or (…, 3): recompute its column only."""
        xp = self.xp
        pos = xp.asarray(pos_m, dtype=self.uav_dist_m.dtype, device=_device(self.uav_dist_m))
        xy, h = split_uav_positions(pos[..., None, :], self.network.uav_height_m, xp)
        if self._row_wise(pos):
            # rows (envs) where UAV j did not move keep their column: recompute the others only
            assert self._column_xy is not None and self._column_h is not None
            old_xy, old_h = self._column_xy[:, j], self._column_h[:, j]
            moved = (xy[:, 0, 0] != old_xy[:, 0]) | (xy[:, 0, 1] != old_xy[:, 1])
            moved |= h[:, 0] != old_h
            if not moved.any():
                return
            if not moved.all():
                self._move_rows(j, np.flatnonzero(moved), xy, h)
                return
            if self._stale_rows is not None:
                self._stale_rows[:] = True
        else:
            self._rate_rows = None
        dist, rx, ok = uav_links(self.network.radio, self.ue_xy_m, xy, h, xp)
        if self.fading is not None:  # the link keeps its small-scale gain
            rx = rx * self.fading[:, j : j + 1]
        if not self._own_positions:  # write into copies, never into the caller's positions
            self.uav_xy_m, self.uav_height_m = xp.copy(self.uav_xy_m), xp.copy(self.uav_height_m)
            self._own_positions = True
        self.uav_xy_m[..., j, :] = xy[..., 0, :]
        self.uav_height_m[..., j] = h[..., 0]
        self.uav_dist_m[..., j] = dist[..., 0]
        self.uav_rx_mw[..., j] = rx[..., 0]
        self.uav_eligible[..., j] = ok[..., 0]
        if self._column_xy is not None and self._column_h is not None:
            self._column_xy[:, j] = xy[..., 0, :]
            self._column_h[:, j] = h[..., 0]

    def _row_wise(self, pos: Array | None = None) -> bool:
        """Numpy (B, U, M) tables (and one position per row): moves and rates go row by row."""
        return (
            self.xp is NUMPY
            and FAST_LINKS
            and _association_kernel is not None
            and isinstance(self.uav_dist_m, np.ndarray)
            and self.uav_dist_m.ndim == 3
            and self._column_xy is not None
            and self._column_xy.shape[:1] == self.uav_dist_m.shape[:1]
            and (pos is None or pos.shape[:-1] == self.uav_dist_m.shape[:1])
        )

    def _move_rows(self, j: int, rows: np.ndarray, xy: np.ndarray, h: np.ndarray) -> None:
        """UAV j's column on `rows` only: the same element-wise operations on fewer rows."""
        ue = self.ue_xy_m[rows] if self.ue_xy_m.ndim == 3 else self.ue_xy_m
        dist, rx, ok = uav_links(self.network.radio, ue, xy[rows], h[rows], NUMPY)
        if self.fading is not None:
            rx = rx * self.fading[:, j : j + 1]
        if not self._own_positions:
            self.uav_xy_m, self.uav_height_m = self.uav_xy_m.copy(), self.uav_height_m.copy()
            self._own_positions = True
        self.uav_xy_m[rows, j, :] = xy[rows, 0, :]
        self.uav_height_m[rows, j] = h[rows, 0]
        self.uav_dist_m[rows, :, j] = dist[..., 0]
        self.uav_rx_mw[rows, :, j] = rx[..., 0]
        self.uav_eligible[rows, :, j] = ok[..., 0]
        assert self._column_xy is not None and self._column_h is not None
        self._column_xy[rows, j] = xy[rows, 0]
        self._column_h[rows, j] = h[rows, 0]
        if self._stale_rows is not None:
            self._stale_rows[rows] = True

    def set_ues(self, ue_xy_m: Array) -> None:
        """The UEs moved to (…, U, 2): recompute every table for the same UAVs.

        Small-scale gains belong to the old links: the new tables are on the mean channel.
        """
        xp = self.xp
        ue = xp.asarray(ue_xy_m, dtype=self.uav_dist_m.dtype, device=_device(self.uav_dist_m))
        self.ue_xy_m = ue
        self.uav_dist_m, self.uav_rx_mw, self.uav_eligible = uav_links(
            self.network.radio, ue, self.uav_xy_m, self.uav_height_m, xp
        )
        self.gbs_dist_m, self.gbs_rx_mw = ground_tables(self.network, ue, xp=xp)
        self.fading = None
        self._rate_rows = None
        if self._column_xy is not None:
            self._column_xy = np.array(self.uav_xy_m, dtype=np.float64)

    def faded(self, fading: Array | None) -> LinkTables:
        """New tables with small-scale power gains h (U, M+G), UAVs then GBSs (None: as is).

        The new tables share the positions and distances with these (moves copy them first).
        """
        if fading is None:
            return self
        xp = self.xp
        h = xp.asarray(fading, dtype=self.uav_rx_mw.dtype, device=_device(self.uav_rx_mw))
        if self.fading is not None:
            raise ValueError("these link tables are faded already")
        m = self.n_uavs
        out = LinkTables(
            self.network, self.ue_xy_m, self.uav_xy_m, self.uav_height_m,
            self.uav_dist_m, self.uav_rx_mw * h[:, :m], self.uav_eligible,
            self.gbs_dist_m, self.gbs_rx_mw * h[:, m:], xp=xp,
        )  # fmt: skip
        out.fading = h  # a later `move_uav` on the new tables keeps the gains
        return out

    def association_sinr(self) -> tuple[Array, Array]:
        """Serving BS (…, U) (UAVs then GBSs, −1 unserved) and linear SINR (…, U)."""
        return association_sinr(
            self.network.radio, self.uav_dist_m, self.uav_rx_mw, self.uav_eligible,
            self.gbs_dist_m, self.gbs_rx_mw, self.xp,
        )  # fmt: skip

    def rates_bps(self) -> Array:
        """Shannon rate of each UE (…, U), bit/s."""
        _, sinr = self.association_sinr()
        return self.network.radio.bandwidth_hz * self.xp.log2(1.0 + sinr)

    def sum_rate_bps(self) -> Array:
        """Sum rate over the UEs (…), bit/s."""
        bandwidth_hz = self.network.radio.bandwidth_hz
        key = tuple(map(id, (self.uav_dist_m, self.uav_rx_mw, self.uav_eligible,
                             self.gbs_dist_m, self.gbs_rx_mw)))  # fmt: skip
        if self._rate_rows is not None and self._stale_rows is not None and key == self._rate_key:
            rows = np.flatnonzero(self._stale_rows)
            if rows.size:
                fast = _association_sinr_compiled(
                    self.network.radio, self.uav_dist_m, self.uav_rx_mw, self.uav_eligible,
                    self.gbs_dist_m, self.gbs_rx_mw, rows=rows,
                )  # fmt: skip
                assert fast is not None  # it applied to these tables before
                # per row the same log2 and pairwise sum over the UEs as on the whole batch
                self._rate_rows[rows] = bandwidth_hz * np.sum(np.log2(1.0 + fast[1]), axis=-1)
                self._stale_rows[:] = False
            return self._rate_rows.copy()
        _, sinr = self.association_sinr()
        out = bandwidth_hz * self.xp.sum(self.xp.log2(1.0 + sinr), axis=-1)
        if self._row_wise() and isinstance(out, np.ndarray) and out.ndim == 1:
            applies = _association_sinr_compiled(
                self.network.radio, self.uav_dist_m, self.uav_rx_mw, self.uav_eligible,
                self.gbs_dist_m, self.gbs_rx_mw, rows=np.zeros(0, np.int64),  # no work: applies?
            )  # fmt: skip
            if applies is not None:  # cache per row from now on
                self._rate_rows = out.copy()
                self._stale_rows = np.zeros(len(out), dtype=bool)
                self._rate_key = key
        return out


def ground_tables(
    network: Network, ue_xy_m: Array, *, xp: Namespace | None = None
) -> tuple[Array, Array]:
    """(…, U, G) distance to each of the network's GBSs and mean received power (mW)."""
    xp = xp or namespace_of(ue_xy_m)
    ue = xp.asarray(ue_xy_m)
    gbs = np.asarray(network.gbs_xy_m, dtype=np.float64).reshape(-1, 2)
    gbs_xy = xp.asarray(gbs, dtype=ue.dtype, device=_device(ue))
    return ground_links(network.radio, ue, gbs_xy, xp)


def _device(x: Array) -> Any:
    return getattr(x, "device", None) if not isinstance(x, np.ndarray) else None


def candidate_rows_log_rate(
    rx_by_candidate: Array,
    eligible_dist_by_candidate: Array,
    nearest_gbs_dist_m: Array,
    nearest_gbs_rx_mw: Array,
    gbs_total_rx_mw: Array,
    noise_mw: float,
    split: bool,
    rows: Array,
    xp: Namespace = NUMPY,
) -> Array:
    """Σ_u ln(1 + SINR_u) of configurations (K, M) of candidate indices → (K,), mean channel.

    The `association_sinr` rule specialised to tables gathered from P candidate positions
    ((P, U) power and eligible distance, inf out of reach) and the GBS tier folded into its
    nearest station: UAVs are added in row order and a later one takes a UE only when strictly
    nearer (ties to the lower index), the GBS keeps ties. One formula for the numpy and the torch
    scorer; on numpy the updates are in place.
    """
    best_rx, dist, total_uav = _rows_serving(rx_by_candidate, eligible_dist_by_candidate, rows, xp)
    return _serving_log_rate(
        best_rx, dist, total_uav, nearest_gbs_dist_m, nearest_gbs_rx_mw, gbs_total_rx_mw,
        noise_mw, split, xp,
    )  # fmt: skip


def appended_rows_log_rate(
    rx_by_candidate: Array,
    eligible_dist_by_candidate: Array,
    nearest_gbs_dist_m: Array,
    nearest_gbs_rx_mw: Array,
    gbs_total_rx_mw: Array,
    noise_mw: float,
    split: bool,
    prefix: Array,
    candidates: Array,
    xp: Namespace = NUMPY,
    chunk_size: int | None = None,
) -> Array:
    """`candidate_rows_log_rate` of the rows [*prefix, c] for each of K candidates c → (K,).

    What a coordinate search asks (one UAV re-placed, the others fixed): the prefix's serving
    power, distance and total power are formed once, (M − 1)·U, and each candidate adds one
    column, K·U, instead of K·M·U for the full rows. The updates are those of the full rows in
    the same order, so on numpy the values are the same to the bit. `chunk_size` candidates at
    a time bound the (chunk, U) temporaries.
    """
    gbs = (nearest_gbs_dist_m, nearest_gbs_rx_mw, gbs_total_rx_mw, noise_mw, split, xp)
    if prefix.shape[0] == 0:
        pre = None
    else:
        pre = _rows_serving(rx_by_candidate, eligible_dist_by_candidate, prefix[None, :], xp)
    n = candidates.shape[0]
    step = n if chunk_size is None else max(int(chunk_size), 1)
    parts = []
    for start in range(0, max(n, 1), step):
        part = candidates[start : start + step]
        if pre is None:
            best_rx, dist, total_uav = _rows_serving(
                rx_by_candidate, eligible_dist_by_candidate, part[:, None], xp
            )
        else:
            pre_rx, pre_dist, pre_total = pre
            rx_c = rx_by_candidate[part]  # fresh gathers: (chunk, U)
            dist_c = eligible_dist_by_candidate[part]
            best_rx = xp.where(dist_c < pre_dist, rx_c, pre_rx)
            dist = xp.minimum_into(dist_c, pre_dist)
            total_uav = xp.add_into(rx_c, pre_total)  # a + b == b + a in IEEE arithmetic
        parts.append(_serving_log_rate(best_rx, dist, total_uav, *gbs))
    return parts[0] if len(parts) == 1 else xp.concat(parts, axis=0)


def each_alone_log_rate(
    rx_by_candidate: Array,
    eligible_dist_by_candidate: Array,
    nearest_gbs_dist_m: Array,
    nearest_gbs_rx_mw: Array,
    gbs_total_rx_mw: Array,
    noise_mw: float,
    split: bool,
    n_moves: int,
    stay: int,
    two_nearest: bool = False,
) -> Array:
    """(M, K) log-rate sums of each UAV's K moves with every other UAV at its `stay` move.

    The candidates are M UAVs × K moves, UAV-major (candidate i·K + k). Row (j, k) is
    `appended_rows_log_rate` of prefix [i·K + stay for i ≠ j, in fleet order] and candidate
    j·K + k, for all j at once: the others' serving UAV is the first nearest (ties to the lower
    index, as the prefix's strict update) and their total power is summed in fleet order with j's
    term an exact 0, so on numpy the values are those of `appended_rows_log_rate` to the bit.
    numpy only (no `xp`): M·(M + K)·U work in a handful of array operations.

    `two_nearest` (large fleets): M·K·U work. The others' first nearest UAV is the fleet's
    first nearest, or its second for that UAV itself (ties to the lower index either way), and
    their total power is the fleet's total less the UAV's own term, which rounds differently
    from the fleet-order sum: the same values to ~1e-12 relative, not to the bit.
    """
    n_uavs = rx_by_candidate.shape[0] // n_moves
    n_ues = rx_by_candidate.shape[1]
    rx = rx_by_candidate.reshape(n_uavs, n_moves, n_ues)
    dist = eligible_dist_by_candidate.reshape(n_uavs, n_moves, n_ues)
    gbs = (nearest_gbs_dist_m, nearest_gbs_rx_mw, gbs_total_rx_mw, noise_mw, split, NUMPY)
    if two_nearest:
        return _each_alone_by_two_nearest(rx, dist, stay, gbs)
    rx_stay, dist_stay = rx[:, stay], dist[:, stay]  # (M, U)
    others = ~np.eye(n_uavs, dtype=bool)  # others[j, i]: UAV i is one of j's others
    if n_uavs > 1:
        # (M, M, U) the others' distances, own one at +inf → first nearest of the others
        masked = np.where(others[:, :, None], dist_stay[None], np.inf)
        best = np.argmin(masked, axis=1)  # (M, U)
        pre_dist = np.min(masked, axis=1)  # the value at `best`, without a gather
        pre_rx = rx_stay[best, np.arange(n_ues)]  # where no other is eligible, never serving
        pre_total = np.zeros((n_uavs, n_ues))
        for i in range(n_uavs):  # fleet order; + 0.0 for j itself is exact
            pre_total += np.where(others[:, i, None], rx_stay[i], 0.0)
        best_rx = np.where(dist < pre_dist[:, None], rx, pre_rx[:, None])
        serving_dist = np.minimum(dist, pre_dist[:, None])
        total_uav = rx + pre_total[:, None]
    else:
        best_rx, serving_dist, total_uav = rx.copy(), dist.copy(), rx.copy()
    log_rates = _serving_log_rate(
        best_rx.reshape(-1, n_ues), serving_dist.reshape(-1, n_ues),
        total_uav.reshape(-1, n_ues), *gbs,
    )  # fmt: skip
    return log_rates.reshape(n_uavs, n_moves)


def _each_alone_by_two_nearest(
    rx: Array, dist: Array, stay: int, gbs: tuple[Any, ...], chunk_uavs: int = 8
) -> Array:
    """`each_alone_log_rate(two_nearest=True)` on the (M, K, U) tables; UAVs in chunks of
    `chunk_uavs` bound the memory to a few (chunk, K, U) arrays."""
    n_uavs, n_moves, n_ues = rx.shape
    rx_stay, dist_stay = rx[:, stay], dist[:, stay]  # (M, U)
    ues = np.arange(n_ues)
    first = np.argmin(dist_stay, axis=0)  # (U,) first nearest, ties to the lower index
    d_first = dist_stay[first, ues]
    without_first = dist_stay.copy()
    without_first[first, ues] = np.inf
    second = np.argmin(without_first, axis=0)
    d_second = without_first[second, ues]
    total_stay = rx_stay.sum(axis=0)
    out = np.empty((n_uavs, n_moves))
    for start in range(0, n_uavs, chunk_uavs):
        js = np.arange(start, min(start + chunk_uavs, n_uavs))
        is_first = first[None, :] == js[:, None]  # (C, U)
        if n_uavs > 1:
            pre_dist = np.where(is_first, d_second, d_first)
            pre_rx = np.where(is_first, rx_stay[second, ues], rx_stay[first, ues])
            pre_total = total_stay - rx_stay[js]
            best_rx = np.where(dist[js] < pre_dist[:, None], rx[js], pre_rx[:, None])
            serving_dist = np.minimum(dist[js], pre_dist[:, None])
            total_uav = rx[js] + pre_total[:, None]
        else:
            best_rx, serving_dist, total_uav = rx[js].copy(), dist[js].copy(), rx[js].copy()
        log_rates = _serving_log_rate(
            best_rx.reshape(-1, n_ues), serving_dist.reshape(-1, n_ues),
            total_uav.reshape(-1, n_ues), *gbs,
        )  # fmt: skip
        out[js] = log_rates.reshape(len(js), n_moves)
    return out


def _rows_serving(
    rx_by_candidate: Array, eligible_dist_by_candidate: Array, rows: Array, xp: Namespace
) -> tuple[Array, Array, Array]:
    """(K, U) serving power, serving distance and total power of the UAVs of each row."""
    n_rows, n_uav = rows.shape
    if n_uav == 0:
        rx = xp.zeros_like_rows(rx_by_candidate, n_rows)
        dist = rx + xp.inf
    else:
        rx = rx_by_candidate[rows[:, 0]]
        dist = eligible_dist_by_candidate[rows[:, 0]]
    best_rx = xp.copy(rx)
    total_uav = rx  # a fresh gather: updated in place below
    for j in range(1, n_uav):
        rx_j = rx_by_candidate[rows[:, j]]
        dist_j = eligible_dist_by_candidate[rows[:, j]]
        best_rx = xp.where_into(best_rx, dist_j < dist, rx_j)
        dist = xp.minimum_into(dist, dist_j)
        total_uav = xp.add_into(total_uav, rx_j)
    return best_rx, dist, total_uav


def _serving_log_rate(
    best_rx: Array,
    dist: Array,
    total_uav: Array,
    nearest_gbs_dist_m: Array,
    nearest_gbs_rx_mw: Array,
    gbs_total_rx_mw: Array,
    noise_mw: float,
    split: bool,
    xp: Namespace,
) -> Array:
    uav_serves = dist < nearest_gbs_dist_m  # strict: ties go to the GBS
    serving = xp.where(uav_serves, best_rx, nearest_gbs_rx_mw)
    if split:
        interference = xp.where(uav_serves, total_uav, gbs_total_rx_mw) - serving
    else:
        interference = total_uav + gbs_total_rx_mw - serving
    interference = xp.maximum_into(interference, 0.0)
    interference = xp.add_into(interference, noise_mw)
    return xp.sum(xp.log1p_into(xp.divide_into(serving, interference)), axis=1)
