"""Path loss: Al-Hourani's probabilistic LoS/NLoS air-to-ground model and a ground power law.

All functions broadcast numpy arrays, or torch tensors (device and dtype kept): the formulas are
written once against an array namespace `xp` (`uavctl.netmodel._xp`), inferred from the inputs
or passed in. Distances are metres, frequencies hertz, losses dB, powers dBm / mW.

Al-Hourani, Kandeepan, Lardner, "Optimal LAP Altitude for Maximum Coverage", IEEE WCL 2014:
    P_LoS(θ) = 1 / (1 + a·exp(−b·(θ − a))),  θ = 180/π · atan(H / r)  (degrees)
    L̄ = FSPL(d) + P_LoS·η_LoS + (1 − P_LoS)·η_NLoS,  d = √(H² + r²)
The seed paper's simplified eq. (3) writes 20·log(H² + r²); that is a typo for 10·log10(H² + r²)
(= 20·log10 d), which is what is implemented here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavctl.netmodel._xp import NumpyNamespace, TorchNamespace, namespace_of

Namespace = NumpyNamespace | TorchNamespace

SPEED_OF_LIGHT_M_S = 299_792_458.0


@dataclass(frozen=True)
class A2GEnvironment:
    """Environment constants of the Al-Hourani model (a, b fitted for θ in degrees)."""

    a: float
    b: float
    eta_los_db: float
    eta_nlos_db: float


A2G_ENVIRONMENTS: dict[str, A2GEnvironment] = {
    "suburban": A2GEnvironment(4.88, 0.43, 0.1, 21.0),
    "urban": A2GEnvironment(9.61, 0.16, 1.0, 20.0),
    "dense-urban": A2GEnvironment(12.08, 0.11, 1.6, 23.0),
    "highrise-urban": A2GEnvironment(27.23, 0.08, 2.3, 34.0),
    # What the seed paper lists under "urban": a and the η's of urban, b of suburban.
    "paper": A2GEnvironment(9.61, 0.43, 0.1, 20.0),
}


def resolve_environment(env: str | A2GEnvironment) -> A2GEnvironment:
    """Return the environment for a preset name (or pass an `A2GEnvironment` through)."""
    if isinstance(env, A2GEnvironment):
        return env
    try:
        return A2G_ENVIRONMENTS[env]
    except KeyError:
        known = ", ".join(sorted(A2G_ENVIRONMENTS))
        raise ValueError(f"unknown A2G environment {env!r}; known: {known}") from None


# The formulas on arrays of the namespace `xp` (no conversion); the public functions convert.
def _fspl_db(d: Any, carrier_hz: float, xp: Namespace) -> Any:
    return 20.0 * xp.log10(4.0 * np.pi * carrier_hz * d / SPEED_OF_LIGHT_M_S)


def _elevation_deg(h: Any, r: Any, xp: Namespace) -> Any:
    return xp.rad2deg(xp.atan2(h, r))


def _p_los(e: A2GEnvironment, h: Any, r: Any, xp: Namespace) -> Any:
    return 1.0 / (1.0 + e.a * xp.exp(-e.b * (_elevation_deg(h, r, xp) - e.a)))


def _height_and_horizontal(height_m: Any, horizontal_m: Any, xp: Namespace) -> tuple[Any, Any]:
    r = xp.asarray(horizontal_m)
    h = xp.asarray_like(height_m, r) if isinstance(height_m, int | float) else xp.asarray(height_m)
    return h, r


def free_space_path_loss_db(
    distance_m: ArrayLike, carrier_hz: float = 2e9, *, xp: Namespace | None = None
) -> NDArray[np.float64]:
    """FSPL = 20·log10(4π·f·d / c)."""
    xp = xp or namespace_of(distance_m)
    return _fspl_db(xp.asarray(distance_m), carrier_hz, xp)


def elevation_deg(
    height_m: ArrayLike, horizontal_m: ArrayLike, *, xp: Namespace | None = None
) -> NDArray[np.float64]:
    """Elevation angle seen from the ground, degrees (90° straight below the UAV)."""
    xp = xp or namespace_of(height_m, horizontal_m)
    return _elevation_deg(*_height_and_horizontal(height_m, horizontal_m, xp), xp)


def los_probability(
    height_m: ArrayLike,
    horizontal_m: ArrayLike,
    env: str | A2GEnvironment = "urban",
    *,
    xp: Namespace | None = None,
) -> NDArray[np.float64]:
    """Probability of line of sight between a UAV at `height_m` and a UE `horizontal_m` away."""
    xp = xp or namespace_of(height_m, horizontal_m)
    h, r = _height_and_horizontal(height_m, horizontal_m, xp)
    return _p_los(resolve_environment(env), h, r, xp)


def a2g_path_loss_db(
    height_m: ArrayLike,
    horizontal_m: ArrayLike,
    env: str | A2GEnvironment = "urban",
    carrier_hz: float = 2e9,
    *,
    xp: Namespace | None = None,
) -> NDArray[np.float64]:
    """Mean air-to-ground path loss, dB: FSPL(d) + P_LoS·η_LoS + (1 − P_LoS)·η_NLoS."""
    e = resolve_environment(env)
    xp = xp or namespace_of(height_m, horizontal_m)
    h, r = _height_and_horizontal(height_m, horizontal_m, xp)
    p_los = _p_los(e, h, r, xp)
    distance_m = xp.sqrt(h * h + r * r)
    excess_db = p_los * e.eta_los_db + (1.0 - p_los) * e.eta_nlos_db
    return _fspl_db(distance_m, carrier_hz, xp) + excess_db


def dbm_to_mw(power_dbm: ArrayLike, *, xp: Namespace | None = None) -> Any:
    """10^(P/10): dBm → mW (a numpy array, or a tensor when given one)."""
    xp = xp or namespace_of(power_dbm)
    return xp.power(10.0, xp.asarray(power_dbm) / 10.0)


def _coverage_function(theta_rad: float, env: A2GEnvironment) -> float:
    """d/dθ of the coverage radius condition (Al-Hourani eq. 10): zero at the optimal elevation.

    With H = r·tan θ and d = r / cos θ, a fixed L_max gives
    ln r = const − ln(1/cos θ) − (ln 10 / 20)·(A·P_LoS(θ)), A = η_LoS − η_NLoS.
    The optimum maximises that right-hand side over θ.
    """
    theta_deg = math.degrees(theta_rad)
    a_db = env.eta_los_db - env.eta_nlos_db
    expo = math.exp(-env.b * (theta_deg - env.a))
    p_los = 1.0 / (1.0 + env.a * expo)
    # dP/dθ (θ in radians): P² · a·b·exp(...) · 180/π
    dp_dtheta = p_los * p_los * env.a * env.b * expo * (180.0 / math.pi)
    return -math.tan(theta_rad) - (math.log(10.0) / 20.0) * a_db * dp_dtheta


def optimal_elevation_deg(env: str | A2GEnvironment = "urban") -> float:
    """Elevation angle that maximises the coverage radius for any path-loss limit and carrier.

    Found by bisection on the derivative of log coverage radius (it is unimodal on (0°, 90°)).
    Urban gives the well-known 42.44°.
    """
    e = resolve_environment(env)
    lo, hi = math.radians(1e-3), math.radians(90.0 - 1e-3)
    # the derivative is positive at low elevation and negative near vertical
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _coverage_function(mid, e) > 0.0:
            lo = mid
        else:
            hi = mid
    return math.degrees(0.5 * (lo + hi))


def coverage_radius_m(
    height_m: float,
    pl_max_db: float,
    env: str | A2GEnvironment = "urban",
    carrier_hz: float = 2e9,
) -> float:
    """Largest horizontal distance at which the mean A2G path loss stays ≤ `pl_max_db`.

    The mean path loss grows monotonically with r at a fixed height, so bisection is exact.
    Returns 0.0 when even the point straight below the UAV exceeds the limit.
    """
    e = resolve_environment(env)
    if float(a2g_path_loss_db(height_m, 0.0, e, carrier_hz)) > pl_max_db:
        return 0.0
    lo, hi = 0.0, 1.0
    while float(a2g_path_loss_db(height_m, hi, e, carrier_hz)) <= pl_max_db:
        hi *= 2.0
        if hi > 1e8:
            raise ValueError("path-loss limit is never reached")
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if float(a2g_path_loss_db(height_m, mid, e, carrier_hz)) <= pl_max_db:
            lo = mid
        else:
            hi = mid
    return lo


def optimal_altitude_m(
    pl_max_db: float, env: str | A2GEnvironment = "urban", carrier_hz: float = 2e9
) -> tuple[float, float]:
    """(altitude_m, coverage_radius_m) at the optimal elevation angle for a path-loss limit."""
    e = resolve_environment(env)
    theta_rad = math.radians(optimal_elevation_deg(e))
    # Along the optimal ray H = r·tan θ; find r where the path loss meets the limit.
    lo, hi = 0.0, 1.0
    while float(a2g_path_loss_db(hi * math.tan(theta_rad), hi, e, carrier_hz)) <= pl_max_db:
        hi *= 2.0
        if hi > 1e8:
            raise ValueError("path-loss limit is never reached")
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if float(a2g_path_loss_db(mid * math.tan(theta_rad), mid, e, carrier_hz)) <= pl_max_db:
            lo = mid
        else:
            hi = mid
    return lo * math.tan(theta_rad), lo


@dataclass(frozen=True)
class GroundPathLoss:
    """Ground base-station path loss L = η·r^α, i.e. η_dB + 10·α·log10(r / 1 m)."""

    eta_db: float
    alpha: float
    min_distance_m: float = 1.0  # the power law diverges at r → 0; a UE on the mast sees 1 m


GROUND_PATH_LOSS_PRESETS: dict[str, GroundPathLoss] = {
    # The paper's premise: a damaged or insufficient ground network.
    "paper": GroundPathLoss(eta_db=30.0, alpha=4.0),
    # 3GPP TR 36.814 macro: 128.1 + 37.6·log10(d / km) at 2 GHz = 15.3 + 37.6·log10(d / m).
    "3gpp-macro": GroundPathLoss(eta_db=15.3, alpha=3.76),
}


def ground_path_loss_db(
    horizontal_m: ArrayLike, model: GroundPathLoss, *, xp: Namespace | None = None
) -> Any:
    """Path loss from a ground base station at horizontal distance r, dB (numpy, or torch when
    given a tensor)."""
    xp = xp or namespace_of(horizontal_m)
    r = xp.maximum(xp.asarray(horizontal_m), model.min_distance_m)
    return model.eta_db + 10.0 * model.alpha * xp.log10(r)
