"""Observation encoders shared by training and the controller (runtime code, numpy only).

The controller builds observations from *reported* positions, so the encoders live here and not
in `uavctl.train`. Every encoder maps the same inputs to one row per UAV:

    encode_observation(spec, uav_xy_m (M, 2), ue_xy_m (U, 2), instant) -> (M, obs_dim) float32

and has a batched form over E episodes, `encode_batch(spec, (E, M, 2), (E, U, 2), (E,))`, which the
batched training environment uses.

Encoders are a registry keyed by (name, version): one class per encoder, holding its own
parameters (a frozen dataclass, `Params`), its output layout as named components with bounds
(`components`, which `observation_space` turns into a Gymnasium `Box`), and `encode`. A bundle
records the name, version and parameters; the loader refuses a (name, version) it does not know,
so that changing an encoder means adding a version, never silently re-reading old weights with new
inputs. Adding an encoder is one class here with `@register_encoder` (docs/contributing.md).

Encodings
---------
`xy` v1 (the paper's state s = (x_uav, y_uav)): the UAV's own position, each coordinate mapped
    from [0, W] (or [0, H]) to [−1, 1]. No parameters.
`grid` v1 (preset `dqn-grid`): own position (2), the other UAVs' positions in fleet order
    (2·(M−1)), all mapped to [−1, 1]; a coarse G×G count grid of the UEs over the area as
    log(1 + share·G²) (0 for an empty cell, log 2 for the uniform density; log-scaled so that a
    hot spot holding most UEs stays within a few units); and the instant phase 2·t/(T−1) − 1.
    obs_dim = 2·M + G² + 1. Parameters: `grid_cells` G.
`grid` v2 (preset `dqn-grid` since v2): v1's values followed by an egocentric P×P UE-count
    patch centred on the UAV (cells of `patch_cell_m`, row-major from the UAV's lower-left, cells
    outside the area count 0), as log(1 + count / expected count of the uniform density). The
    global grid only says where the crowd is; the patch says which of the five moves gains users
    at the 50 m scale of one step. obs_dim = 2·M + G² + 1 + P². Parameters: `grid_cells`,
    `patch_cells` P, `patch_cell_m`.

`ego` v1 (crowd-position invariant): own (x, y) (for the edges), the other UAVs' offsets
    (dx, dy) / (W, H), a fine P×P and a coarse Q×Q egocentric UE-count patch (cells of
    `patch_cell_m` and `coarse_cell_m`), the instant phase; no absolute UE grid, so what is
    learned about a crowd in one place carries to a crowd elsewhere. obs_dim = 2·M + P² + Q² + 1.
`ego` v2 (motion-aware): v1's values followed by the same fine and coarse patches of where the
    UEs will be `forecast_instants` ahead if each keeps its mean velocity over the last
    `motion_lag_instants` (clipped to the area; no motion before the second instant). A snapshot
    says where the crowd is, not where it goes: this is what a mover needs to leave a hot spot
    with the crowd instead of after it. The encoder reads the UE positions of `lag` instants ago
    (`encode_batch(..., ue_past_xy_m=, past_lag_instants=)`; `UEHistory` keeps them at run time).
    obs_dim = 2·M + 2·(P² + Q²) + 1.

`ego` v4 (long probes): v3's values followed by twelve more gains, each reading 1 at +30 % of the
    sum rate (`PROBE_GAIN_FULL_SCALE_PCT`; a one-step gain reads 1 at +10 %): each of
    the four directions probed at `probe_near_steps` and `probe_far_steps` steps on the current
    UEs (8, near first), and at the far distance on the UEs' forecast
    `probe_forecast_instants` ahead (4). A fine-tune from a v3
    bundle starts with zero weights on them (the parent's policy exactly).

`ego-set` v1 (fleet- and area-agnostic, policy `dqn-fleet`): everything in metres around the UAV,
    nothing normalised by the area or bound to the fleet size, so one network serves any fleet
    in any area: the UE density at three scales (S×S egocentric patches of `fine_cell_m`,
    `mid_cell_m`, `coarse_cell_m` cells, as log(1 + share of all UEs per km² /
    `density_ref_share_per_km2`)), the distances to the four area edges (km, capped at
    `edge_cap_m`), the instant phase, then `n_neighbours` slots (dx, dy, distance in km, valid)
    of the nearest other UAVs and `n_gbs` slots of the nearest ground stations, nearest first,
    padded with zeros and valid = 0 when there are fewer. The slots are a *set*: the deep-set
    network (`uavctl.policy.deepset`) pools them order-free. The patches come from one
    summed-area table of the UEs on a `base_cell_m` grid (patch corners snapped to it), so the
    cost is O(U + area / base_cell²) per instant, not O(M·U). The ground stations are a property
    of the scenario, bound with `ObservationSpec.bind`.

`ego-set` v2 (policy `dqn-fleet-guard`): v1 and the five move gains of `ego` v3, each × M/4
    (the paper fleet's scale, as the `dqn-fleet` reward), for a `gain-margin` action filter.

Gymnasium is not needed at run time: `components` and `bounds` are numpy; only
`observation_space` imports `gymnasium.spaces` (the `rl` extra), for RL libraries.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavctl.netmodel._kernels import HAVE_NUMBA
from uavctl.netmodel.mobility import MOVES, STAY

if HAVE_NUMBA:
    from numba import njit

FloatArray = NDArray[np.float64]

# fields older bundles wrote for every encoding (an `xy` bundle carried `grid_cells: 8`): read
# and dropped when the encoder does not declare them
_LEGACY_FIELDS = frozenset({"grid_cells", "patch_cells", "patch_cell_m"})
_COMMON_FIELDS = ("encoding", "version", "n_uavs", "width_m", "height_m", "instants")


class ObservationError(ValueError):
    """Unknown encoding/version, bad parameters or inputs of the wrong shape."""


@dataclass(frozen=True)
class Component:
    """A named slice of the observation vector and the bounds of its values."""

    name: str
    size: int
    low: float
    high: float


@dataclass(frozen=True)
class NoParams:
    """An encoder without parameters."""


class Encoder:
    """One observation encoding (name, version). Subclasses set `name`, `version`, `Params`."""

    name: ClassVar[str]
    version: ClassVar[int]
    Params: ClassVar[type] = NoParams
    summary: ClassVar[str] = ""

    def components(self, spec: ObservationSpec) -> list[Component]:
        raise NotImplementedError

    def encode(
        self, spec: ObservationSpec, uav_xy_m: FloatArray, ue_xy_m: FloatArray, t: FloatArray
    ) -> FloatArray:
        """(E, M, 2) UAVs, (E, U, 2) UEs, (E,) instants → (E, M, obs_dim) float64."""
        raise NotImplementedError

    def past_instants(self, spec: ObservationSpec) -> int:
        """How many instants back this encoder reads the UEs (0: the snapshot alone)."""
        return 0

    def encode_past(
        self,
        spec: ObservationSpec,
        uav_xy_m: FloatArray,
        ue_xy_m: FloatArray,
        t: FloatArray,
        ue_past_xy_m: FloatArray,
        lag: FloatArray,
    ) -> FloatArray:
        """`encode` with the UEs of `lag` (E,) instants ago, (E, U, 2) (lag 0: none known)."""
        return self.encode(spec, uav_xy_m, ue_xy_m, t)

    uses_ues: ClassVar[bool] = True  # whether `encode` reads the UE positions
    uses_gbs: ClassVar[bool] = False  # whether `encode` reads `spec.gbs_xy_m`
    # whether `encode` scores moves with the network model (`spec.network`, `spec.step_m`)
    uses_network: ClassVar[bool] = False
    fleet_agnostic: ClassVar[bool] = False  # obs_dim does not depend on the fleet or the area


ENCODERS: dict[tuple[str, int], Encoder] = {}


def register_encoder(cls: type[Encoder]) -> type[Encoder]:
    """Class decorator: add an encoder to the registry (one instance per (name, version))."""
    key = (cls.name, cls.version)
    if key in ENCODERS:
        raise ValueError(f"observation encoder {key} registered twice")
    ENCODERS[key] = cls()
    return cls


def known_encodings() -> dict[str, tuple[int, ...]]:
    """name → the versions this code can encode."""
    out: dict[str, list[int]] = {}
    for name, version in sorted(ENCODERS):
        out.setdefault(name, []).append(version)
    return {k: tuple(v) for k, v in out.items()}


def get_encoder(encoding: str, version: int) -> Encoder:
    enc = ENCODERS.get((encoding, int(version)))
    if enc is not None:
        return enc
    known = known_encodings()
    if encoding not in known:
        raise ObservationError(f"unknown observation encoding {encoding!r}; known: {sorted(known)}")
    raise ObservationError(
        f"observation encoding {encoding!r} version {version} is not known to "
        f"this uavctl (known versions: {list(known[encoding])})"
    )


def encoder_parameter_names(encoding: str, version: int) -> tuple[str, ...]:
    """The parameters an encoder declares (training takes exactly these from its `Args`)."""
    return tuple(f.name for f in dataclasses.fields(get_encoder(encoding, version).Params))


class ObservationSpec:
    """The encoding (name, version), the scenario's scales and the encoder's own parameters.

    `ObservationSpec("grid", 2, M, W, H, T, grid_cells=8, patch_cells=7, patch_cell_m=250.0)`;
    a parameter the encoder does not declare is an error, one not given takes its default."""

    __slots__ = (
        "encoder",
        "encoding",
        "gbs_xy_m",
        "height_m",
        "instants",
        "n_uavs",
        "network",
        "params",
        "step_m",
        "version",
        "width_m",
    )
    # (declared for type checkers; the slots are set once in __init__)
    encoder: Encoder
    encoding: str
    version: int
    n_uavs: int
    width_m: float
    height_m: float
    instants: int
    params: Any  # the encoder's own `Params` dataclass
    gbs_xy_m: tuple[tuple[float, float], ...]  # ground stations (encoders with `uses_gbs`)
    # the scenario's network model and step length (encoders with `uses_network`); bound at run
    # time from the scenario flown, never saved: not part of the spec's identity
    network: Any
    step_m: float | None

    def __init__(
        self,
        encoding: str,
        version: int,
        n_uavs: int,
        width_m: float,
        height_m: float,
        instants: int,
        gbs_xy_m: Any = (),
        **params: Any,
    ) -> None:
        encoder = get_encoder(encoding, version)
        declared = {f.name: f for f in dataclasses.fields(encoder.Params)}
        unknown = set(params) - set(declared)
        if unknown:
            raise ObservationError(
                f"observation encoding {encoding!r} v{version} has no parameter(s) "
                f"{sorted(unknown)}; its parameters: {sorted(declared) or 'none'}"
            )
        typed = {k: cast(Any, type(declared[k].default))(v) for k, v in params.items()}
        values = encoder.Params(**typed)
        for f in dataclasses.fields(values):
            v = getattr(values, f.name)
            if not v > 0:
                raise ObservationError(f"observation parameter {f.name} = {v!r} must be > 0")
        setattr_ = object.__setattr__
        setattr_(self, "encoder", encoder)
        setattr_(self, "encoding", str(encoding))
        setattr_(self, "version", int(version))
        setattr_(self, "n_uavs", int(n_uavs))
        setattr_(self, "width_m", float(width_m))
        setattr_(self, "height_m", float(height_m))
        setattr_(self, "instants", int(instants))
        setattr_(self, "params", values)
        gbs = np.asarray(gbs_xy_m, dtype=np.float64).reshape(-1, 2)
        setattr_(self, "gbs_xy_m", tuple((float(x), float(y)) for x, y in gbs))
        setattr_(self, "network", None)
        setattr_(self, "step_m", None)

    def with_model(self, network: Any, step_m: float) -> ObservationSpec:
        """This spec with the network model and step length an encoder that scores moves
        (`uses_network`) needs; the same spec for any other encoder."""
        if not self.encoder.uses_network:
            return self
        out = ObservationSpec.from_json(self.to_json())
        object.__setattr__(out, "network", network)
        object.__setattr__(out, "step_m", float(step_m))
        return out

    def with_scenario_model(self, scenario: Any) -> ObservationSpec:
        """`with_model` from a `Scenario` (its `network()` and `uav_step_m`) or any object
        with `network` and `uav_step_m` attributes."""
        if not self.encoder.uses_network:
            return self
        network = scenario.network() if callable(scenario.network) else scenario.network
        return self.with_model(network, scenario.uav_step_m)

    def bind(self, scenario: Any) -> ObservationSpec:
        """This encoding with its parameters, on another scenario's fleet, area, horizon and
        ground stations (a fleet-agnostic policy flown elsewhere than where it was trained)."""
        return ObservationSpec(
            self.encoding,
            self.version,
            scenario.n_uavs,
            scenario.width_m,
            scenario.height_m,
            scenario.instants,
            gbs_xy_m=scenario.gbs_xy_m if self.encoder.uses_gbs else (),
            **dataclasses.asdict(self.params),
        ).with_scenario_model(scenario)

    def without_move_gains(self) -> ObservationSpec:
        """The encoding this one extends by the five move gains (`ego-set` v2 → v1, `ego`
        v3 → v2), with the same scales and parameters: what a budgeted action filter encodes
        where the moves are not scored (`uavctl.policy.action_filter`), and what a bundle whose
        forecast leaves the gains on the present UEs encodes on the forecast
        (`uavctl.policy.ue_forecast`)."""
        version = getattr(self.encoder, "version_without_gains", None)
        if version is None:
            raise ObservationError(
                f"observation encoding {self.encoding!r} v{self.version} does not end with the "
                "move gains of another encoding"
            )
        return ObservationSpec(
            self.encoding, version, self.n_uavs, self.width_m, self.height_m, self.instants,
            gbs_xy_m=self.gbs_xy_m, **dataclasses.asdict(self.params),
        )  # fmt: skip

    @property
    def ends_with_move_gains(self) -> bool:
        """Whether the last five values are the move gains of `without_move_gains`' encoding."""
        return (
            getattr(self.encoder, "version_without_gains", None) is not None
            and getattr(self.encoder, "gains_fleet_scaled", None) is not None
        )

    def move_gains(self, uav_xy_m: FloatArray, ue_xy_m: FloatArray) -> FloatArray:
        """(M, 2) UAVs, (U, 2) UEs → (M, 5): this encoding's `move_gain` values on these UEs
        (its last five values; the spec bound to a network model)."""
        if not self.ends_with_move_gains:
            raise ObservationError(
                f"observation encoding {self.encoding!r} v{self.version} does not end with the "
                "move gains"
            )
        scaled = self.encoder.gains_fleet_scaled  # type: ignore[attr-defined]
        uav = np.asarray(uav_xy_m, dtype=np.float64)[None, :, :2]
        ue = np.asarray(ue_xy_m, dtype=np.float64)[None, :, :2]
        return move_gains(self, uav, ue, fleet_scaled=bool(scaled))[0]

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("ObservationSpec is immutable")

    def _key(self) -> tuple[Any, ...]:
        return (*(getattr(self, f) for f in _COMMON_FIELDS), self.params, self.gbs_xy_m)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ObservationSpec) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        common = ", ".join(f"{f}={getattr(self, f)!r}" for f in _COMMON_FIELDS)
        return f"ObservationSpec({common}, params={self.params!r})"

    @property
    def components(self) -> list[Component]:
        return self.encoder.components(self)

    @property
    def past_instants(self) -> int:
        """How many instants back the encoder reads the UEs (0: the current snapshot only)."""
        return self.encoder.past_instants(self)

    @property
    def obs_dim(self) -> int:
        return sum(c.size for c in self.components)

    def bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(low, high) of every observation value (obs_dim,), numpy only."""
        comps = self.components
        low = np.concatenate([np.full(c.size, c.low, np.float32) for c in comps])
        high = np.concatenate([np.full(c.size, c.high, np.float32) for c in comps])
        return low, high

    def to_json(self) -> dict[str, Any]:
        return {
            **{f: getattr(self, f) for f in _COMMON_FIELDS},
            **dataclasses.asdict(self.params),
            **({"gbs_xy_m": [list(g) for g in self.gbs_xy_m]} if self.gbs_xy_m else {}),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ObservationSpec:
        try:
            encoding, version = str(data["encoding"]), int(data["version"])
            common = [data[f] for f in _COMMON_FIELDS[2:]]
        except KeyError as exc:
            raise ObservationError(f"observation spec: missing field {exc.args[0]!r}") from None
        declared = set(encoder_parameter_names(encoding, version))
        params = {}
        for k, v in data.items():
            if k in _COMMON_FIELDS or k == "gbs_xy_m":
                continue
            if k in declared:
                params[k] = v
            elif k not in _LEGACY_FIELDS:
                raise ObservationError(
                    f"observation spec: field {k!r} is not a parameter of {encoding!r} v{version}"
                )
        n_uavs, width_m, height_m, instants = common
        for name, value, kinds in (
            ("n_uavs", n_uavs, (int,)), ("width_m", width_m, (int, float)),
            ("height_m", height_m, (int, float)), ("instants", instants, (int,)),
        ):  # fmt: skip
            if isinstance(value, bool) or not isinstance(value, kinds) or not value > 0:
                raise ObservationError(
                    f"observation spec: field {name} = {value!r} must be a number > 0"
                    + ("" if kinds == (int, float) else " (an integer)")
                )
        gbs = data.get("gbs_xy_m", ())
        return cls(encoding, version, n_uavs, width_m, height_m, instants, gbs, **params)

    @classmethod
    def for_scenario(
        cls, encoding: str, version: int, scenario: Any, **params: Any
    ) -> ObservationSpec:
        """Spec with the normalisation taken from a `Scenario`."""
        return cls(
            encoding,
            version,
            scenario.n_uavs,
            scenario.width_m,
            scenario.height_m,
            scenario.instants,
            gbs_xy_m=scenario.gbs_xy_m if get_encoder(encoding, version).uses_gbs else (),
            **params,
        ).with_scenario_model(scenario)


def observation_space(spec: ObservationSpec) -> Any:
    """The observation as a Gymnasium `Box` with each component's bounds (needs `gymnasium`)."""
    from gymnasium import spaces

    low, high = spec.bounds()
    return spaces.Box(low, high, dtype=np.float32)


# --- building blocks ---------------------------------------------------------------------------


def _scaled_xy(spec: ObservationSpec, xy_m: FloatArray) -> FloatArray:
    scale = np.array([spec.width_m, spec.height_m])
    return 2.0 * xy_m / scale - 1.0


def _others(own: FloatArray) -> FloatArray:
    """(E, M, 2) → (E, M, 2(M−1)): the other UAVs in fleet order, skipping self."""
    n_env, m = own.shape[:2]
    idx = np.array([[k for k in range(m) if k != j] for j in range(m)], dtype=np.int64)
    return own[:, idx, :].reshape(n_env, m, 2 * (m - 1))


def _ue_count_grid(g: int, spec: ObservationSpec, ue_xy_m: FloatArray) -> FloatArray:
    """(E, U, 2) UEs → (E, G²) log(1 + share·G²), cells row-major from (0, 0)."""
    n_env, n_ue = ue_xy_m.shape[:2]
    col = np.clip((ue_xy_m[..., 0] / spec.width_m * g).astype(np.int64), 0, g - 1)
    row = np.clip((ue_xy_m[..., 1] / spec.height_m * g).astype(np.int64), 0, g - 1)
    flat = row * g + col + (np.arange(n_env) * g * g)[:, None]
    counts = np.bincount(flat.ravel(), minlength=n_env * g * g).reshape(n_env, g * g)
    return np.log1p(counts * (g * g / max(n_ue, 1)))


def _ue_patch_counts(p: int, c: float, uav_xy_m: FloatArray, ue_xy_m: FloatArray) -> FloatArray:
    """(E, M, P²) how many UEs fall in each cell of each UAV's P×P patch of side-c cells."""
    if HAVE_NUMBA and FAST_PATCHES and uav_xy_m.dtype == np.float64 and ue_xy_m.dtype == np.float64:
        return _patch_counts_kernel(
            int(p), float(c), np.ascontiguousarray(uav_xy_m), np.ascontiguousarray(ue_xy_m)
        )
    n_env, m = uav_xy_m.shape[:2]
    rel = (ue_xy_m[:, None, :, :] - uav_xy_m[:, :, None, :]) / c + p / 2.0  # (E, M, U, 2)
    cx, cy = np.floor(rel[..., 0]), np.floor(rel[..., 1])
    inside = (cx >= 0) & (cx < p) & (cy >= 0) & (cy < p)  # not np.all(axis=-1): half the time
    flat = (cy * p + cx).astype(np.int64) + (np.arange(n_env * m) * p * p).reshape(n_env, m, 1)
    counts = np.bincount(flat[inside], minlength=n_env * m * p * p).reshape(n_env, m, p * p)
    return counts.astype(np.float64)


# FAST_PATCHES = False forces the array code of `_ue_patch_counts` (tests/test_fast_paths.py
# compares the two): the kernel does the same float64 operations per UE, so the same counts
FAST_PATCHES = True

if HAVE_NUMBA:

    @njit(cache=True)
    def _patch_counts_kernel(
        p: int, c: float, uav_xy_m: FloatArray, ue_xy_m: FloatArray
    ) -> FloatArray:  # pragma: no cover - compiled
        n_env, m = uav_xy_m.shape[0], uav_xy_m.shape[1]
        n_ue = ue_xy_m.shape[1]
        half = p / 2.0
        out = np.zeros((n_env, m, p * p))
        for e in range(n_env):
            for j in range(m):
                ux, uy = uav_xy_m[e, j, 0], uav_xy_m[e, j, 1]
                for u in range(n_ue):
                    cx = np.floor((ue_xy_m[e, u, 0] - ux) / c + half)
                    cy = np.floor((ue_xy_m[e, u, 1] - uy) / c + half)
                    if cx >= 0 and cx < p and cy >= 0 and cy < p:
                        out[e, j, int(cy * p + cx)] += 1.0
        return out

else:  # pragma: no cover - without numba the array code runs
    _patch_counts_kernel = None  # type: ignore[assignment]


def _ue_patch(
    p: int, c: float, spec: ObservationSpec, uav_xy_m: FloatArray, ue_xy_m: FloatArray
) -> FloatArray:
    """(E, M, 2) UAVs, (E, U, 2) UEs → (E, M, P²) egocentric log-count patch per UAV."""
    n_ue = ue_xy_m.shape[1]
    counts = _ue_patch_counts(p, c, uav_xy_m, ue_xy_m)
    expected = max(n_ue, 1) * c * c / (spec.width_m * spec.height_m)
    return np.log1p(counts / expected)


def _phase(spec: ObservationSpec, t: FloatArray) -> FloatArray:
    return 2.0 * t / max(spec.instants - 1, 1) - 1.0


def _bcast(x: FloatArray, m: int) -> FloatArray:
    """(E, K) fleet-wide values → (E, M, K), the same row for every UAV."""
    return np.broadcast_to(x[:, None, :], (x.shape[0], m, x.shape[1]))


# --- the encoders ------------------------------------------------------------------------------


@register_encoder
class XYEncoder(Encoder):
    name = "xy"
    version = 1
    summary = "own (x, y) scaled to [−1, 1] (the paper's state)"
    uses_ues = False

    def components(self, spec: ObservationSpec) -> list[Component]:
        return [Component("own_xy", 2, -1.0, 1.0)]

    def encode(
        self, spec: ObservationSpec, uav_xy_m: FloatArray, ue_xy_m: FloatArray, t: FloatArray
    ) -> FloatArray:
        return _scaled_xy(spec, uav_xy_m)


@dataclass(frozen=True)
class GridParams:
    grid_cells: int = 8  # G of the G×G UE-count grid over the area


@register_encoder
class GridEncoder(Encoder):
    name = "grid"
    version = 1
    Params: ClassVar[type] = GridParams
    summary = "own and others' (x, y), a G×G UE-count grid, the instant phase"

    def components(self, spec: ObservationSpec) -> list[Component]:
        g = spec.params.grid_cells
        return [
            Component("own_xy", 2, -1.0, 1.0),
            Component("others_xy", 2 * (spec.n_uavs - 1), -1.0, 1.0),
            Component("ue_grid", g * g, 0.0, float(np.log1p(g * g))),  # every UE in one cell
            Component("phase", 1, -1.0, 1.0),
        ]

    def encode(
        self, spec: ObservationSpec, uav_xy_m: FloatArray, ue_xy_m: FloatArray, t: FloatArray
    ) -> FloatArray:
        m = uav_xy_m.shape[1]
        own = _scaled_xy(spec, uav_xy_m)
        grid = _ue_count_grid(spec.params.grid_cells, spec, ue_xy_m)
        return np.concatenate(
            [own, _others(own), _bcast(grid, m), _bcast(_phase(spec, t)[:, None], m)], axis=-1
        )


@dataclass(frozen=True)
class GridPatchParams:
    grid_cells: int = 8  # G of the G×G UE-count grid over the area
    patch_cells: int = 7  # P of the egocentric P×P UE-count patch
    patch_cell_m: float = 250.0  # cell side of that patch (m)


@register_encoder
class GridPatchEncoder(GridEncoder):
    name = "grid"
    version = 2
    Params: ClassVar[type] = GridPatchParams
    summary = "grid v1 + an egocentric P×P UE-count patch around the UAV"

    def components(self, spec: ObservationSpec) -> list[Component]:
        p, c = spec.params.patch_cells, spec.params.patch_cell_m
        every_ue_in_one_cell = spec.width_m * spec.height_m / (c * c)
        return [
            *super().components(spec),
            Component("ue_patch", p * p, 0.0, float(np.log1p(every_ue_in_one_cell))),
        ]

    def encode(
        self, spec: ObservationSpec, uav_xy_m: FloatArray, ue_xy_m: FloatArray, t: FloatArray
    ) -> FloatArray:
        p, c = spec.params.patch_cells, spec.params.patch_cell_m
        patch = _ue_patch(p, c, spec, uav_xy_m, ue_xy_m)
        return np.concatenate([super().encode(spec, uav_xy_m, ue_xy_m, t), patch], axis=-1)


@dataclass(frozen=True)
class EgoParams:
    patch_cells: int = 7  # P of the fine egocentric P×P UE-count patch
    patch_cell_m: float = 250.0  # its cell side (m)
    coarse_cells: int = 5  # Q of the coarse egocentric Q×Q patch (where the crowd is)
    coarse_cell_m: float = 1000.0  # its cell side (m)


@register_encoder
class EgoEncoder(Encoder):
    """Everything relative to the UAV, so that what it learns about one crowd position holds
    for a crowd elsewhere: own (x, y) (for the area edges), the other UAVs' offsets (dx, dy) / W
    in fleet order, a fine and a coarse egocentric UE-count patch (log(1 + count / expected)),
    the instant phase. No absolute UE grid."""

    name = "ego"
    version = 1
    Params: ClassVar[type] = EgoParams
    summary = "own (x, y), others' offsets, fine + coarse egocentric UE patches, phase"

    def components(self, spec: ObservationSpec) -> list[Component]:
        p = spec.params
        area = spec.width_m * spec.height_m
        return [
            Component("own_xy", 2, -1.0, 1.0),
            Component("others_offset", 2 * (spec.n_uavs - 1), -1.0, 1.0),
            Component("ue_patch", p.patch_cells**2, 0.0, float(np.log1p(area / p.patch_cell_m**2))),
            Component(
                "ue_coarse", p.coarse_cells**2, 0.0, float(np.log1p(area / p.coarse_cell_m**2))
            ),
            Component("phase", 1, -1.0, 1.0),
        ]

    def encode(
        self, spec: ObservationSpec, uav_xy_m: FloatArray, ue_xy_m: FloatArray, t: FloatArray
    ) -> FloatArray:
        p = spec.params
        m = uav_xy_m.shape[1]
        scale = np.array([spec.width_m, spec.height_m])
        offsets = (_others(uav_xy_m) - np.tile(uav_xy_m, (1, 1, m - 1))) / np.tile(scale, m - 1)
        return np.concatenate(
            [
                _scaled_xy(spec, uav_xy_m),
                offsets,
                _ue_patch(p.patch_cells, p.patch_cell_m, spec, uav_xy_m, ue_xy_m),
                _ue_patch(p.coarse_cells, p.coarse_cell_m, spec, uav_xy_m, ue_xy_m),
                _bcast(_phase(spec, t)[:, None], m),
            ],
            axis=-1,
        )


@dataclass(frozen=True)
class EgoMotionParams(EgoParams):
    motion_lag_instants: int = 5  # velocity = displacement over this many instants / that many
    forecast_instants: float = 10.0  # the forecast patches show the UEs this far ahead


def forecast_ue_xy_m(
    spec: ObservationSpec,
    ue_xy_m: FloatArray,
    ue_past_xy_m: FloatArray,
    lag: FloatArray,
    ahead_instants: float,
) -> FloatArray:
    """(E, U, 2) where each UE will be `ahead_instants` on at its mean velocity over the last
    `lag` (E,) instants, clipped to the area; where lag is 0 the UEs stay."""
    lag = np.asarray(lag, dtype=np.float64).reshape(-1, 1, 1)
    velocity = np.where(lag > 0, (ue_xy_m - ue_past_xy_m) / np.maximum(lag, 1.0), 0.0)
    ahead = ue_xy_m + velocity * ahead_instants
    return np.clip(ahead, 0.0, np.array([spec.width_m, spec.height_m]))


@register_encoder
class EgoMotionEncoder(EgoEncoder):
    """`ego` v1 and the same two patches of the UEs' constant-velocity forecast."""

    name = "ego"
    version = 2
    Params: ClassVar[type] = EgoMotionParams
    summary = "ego v1 + fine and coarse patches of the UEs forecast from their recent motion"

    def past_instants(self, spec: ObservationSpec) -> int:
        return int(spec.params.motion_lag_instants)

    def components(self, spec: ObservationSpec) -> list[Component]:
        now = super().components(spec)
        patch, coarse = now[2], now[3]
        return [
            *now,
            Component("ue_patch_forecast", patch.size, patch.low, patch.high),
            Component("ue_coarse_forecast", coarse.size, coarse.low, coarse.high),
        ]

    def encode(
        self, spec: ObservationSpec, uav_xy_m: FloatArray, ue_xy_m: FloatArray, t: FloatArray
    ) -> FloatArray:
        raise _needs_past_ues(spec)

    def encode_past(
        self,
        spec: ObservationSpec,
        uav_xy_m: FloatArray,
        ue_xy_m: FloatArray,
        t: FloatArray,
        ue_past_xy_m: FloatArray,
        lag: FloatArray,
    ) -> FloatArray:
        p = spec.params
        now = EgoEncoder.encode(self, spec, uav_xy_m, ue_xy_m, t)
        ahead = forecast_ue_xy_m(spec, ue_xy_m, ue_past_xy_m, lag, p.forecast_instants)
        return np.concatenate(
            [
                now,
                _ue_patch(p.patch_cells, p.patch_cell_m, spec, uav_xy_m, ahead),
                _ue_patch(p.coarse_cells, p.coarse_cell_m, spec, uav_xy_m, ahead),
            ],
            axis=-1,
        )


def _require_model(spec: ObservationSpec) -> float:
    """The bound step length (m); an ObservationError when no network model is bound."""
    if spec.network is None or spec.step_m is None:
        raise ObservationError(
            f"observation encoding {spec.encoding!r} v{spec.version} scores each move with the "
            "network model: bind the spec to the scenario flown (ObservationSpec.with_model)"
        )
    return float(spec.step_m)


def _rates_alone(
    spec: ObservationSpec,
    uav_xy_m: FloatArray,
    ue_xy_m: FloatArray,
    probe_distances_m: tuple[float, ...] = (),
) -> FloatArray:
    """(E, M, 5 + 4·L) mean-channel sum rates, bit/s, if the UAV alone took each of the five
    moves (`MOVES` order) and then moved each probe distance in each of the four directions
    (`MOVES` order without stay, distance-major), clamped to the area, the others in place: one
    `MoveScorer` (one path-loss table) an environment for all of them."""
    from uavctl.netmodel.network import MoveScorer

    step_m = _require_model(spec)
    directions = np.delete(MOVES, STAY, axis=0)
    moves = np.concatenate([MOVES * step_m, *(directions * d for d in probe_distances_m)])
    n_env, m, _ = uav_xy_m.shape
    out = np.empty((n_env, m, len(moves)))
    for e in range(n_env):
        scorer = MoveScorer(
            spec.network, ue_xy_m[e], uav_xy_m[e], moves, (spec.width_m, spec.height_m)
        )
        out[e] = scorer.rates_alone(STAY)
    return out


def _one_step_gains(rates: FloatArray, fleet_scaled: bool) -> FloatArray:
    """`_rates_alone`'s first five columns → `move_gains`' values."""
    from uavctl.netmodel.reward import RATE_CHANGE_CLIP, rate_change_reward
    from uavctl.netmodel.reward import fleet_scaled as to_fleet_scale

    gains = rate_change_reward(rates[..., STAY : STAY + 1], rates[..., : len(MOVES)])
    if fleet_scaled:
        gains = to_fleet_scale(gains, rates.shape[1])
    return gains / RATE_CHANGE_CLIP


def move_gains(
    spec: ObservationSpec, uav_xy_m: FloatArray, ue_xy_m: FloatArray, fleet_scaled: bool = False
) -> FloatArray:
    """(E, M, 2) UAVs, (E, U, 2) UEs → (E, M, 5): the mean-channel sum-rate change if the UAV
    alone took each of the five moves (`MOVES` order, clamped to the area; the others stay),
    on the `rate-change` reward's scale (100 × relative change, clipped to ±10) / 10; with
    `fleet_scaled`, on the paper fleet's scale (`uavctl.netmodel.reward.fleet_scaled`)."""
    return _one_step_gains(_rates_alone(spec, uav_xy_m, ue_xy_m), fleet_scaled)


@register_encoder
class EgoGainEncoder(EgoMotionEncoder):
    """`ego` v2 and what each of the UAV's five moves would gain now: the mean-channel sum-rate
    change of that move alone on the current snapshot, scored by the scenario's network model
    (`spec.network`, bound from the scenario flown). The snapshot patches say where the users
    are; these say exactly which move serves them better, in any crowd (docs/dqn.md)."""

    name = "ego"
    version = 3
    Params: ClassVar[type] = EgoMotionParams
    summary = "ego v2 + each move's immediate sum-rate gain (network model)"
    uses_network = True
    version_without_gains: ClassVar[int | None] = 2  # v2's values are this one's first values
    gains_fleet_scaled: ClassVar[bool] = False

    def components(self, spec: ObservationSpec) -> list[Component]:
        return [*super().components(spec), Component("move_gain", 5, -1.0, 1.0)]

    def encode_past(
        self,
        spec: ObservationSpec,
        uav_xy_m: FloatArray,
        ue_xy_m: FloatArray,
        t: FloatArray,
        ue_past_xy_m: FloatArray,
        lag: FloatArray,
    ) -> FloatArray:
        motion = super().encode_past(spec, uav_xy_m, ue_xy_m, t, ue_past_xy_m, lag)
        return np.concatenate([motion, move_gains(spec, uav_xy_m, ue_xy_m)], axis=-1)


@dataclass(frozen=True)
class EgoProbeParams(EgoMotionParams):
    probe_near_steps: int = 4  # the near probes move this many steps (200 m at 50 m a step)
    probe_far_steps: int = 10  # the far probes: across the valleys a one-step gain cannot see
    probe_forecast_instants: float = 10.0  # the forecast probes see the UEs this far ahead

    def __post_init__(self) -> None:
        if not 1 <= self.probe_near_steps < self.probe_far_steps:
            raise ObservationError(
                f"observation parameters probe_near_steps = {self.probe_near_steps}, "
                f"probe_far_steps = {self.probe_far_steps}: need 1 <= near < far (equal steps "
                "would give four inputs twice)"
            )


# a probe's gain reads 1 at +30 % of the sum rate (a one-step gain's scale, ±10 %, saturates)
PROBE_GAIN_FULL_SCALE_PCT = 30.0


def probe_gains(
    spec: ObservationSpec,
    uav_xy_m: FloatArray,
    ue_xy_m: FloatArray,
    distances_m: tuple[float, ...],
    with_one_step: bool = False,
) -> FloatArray:
    """(E, M, 2) UAVs, (E, U, 2) UEs → (E, M, 4·L): the mean-channel sum-rate change if the UAV
    alone moved each of the L distances in each of the four directions (`MOVES` order without
    stay, distance-major, clamped to the area; the others stay), as a share of
    `PROBE_GAIN_FULL_SCALE_PCT`, clipped to ±1. With `with_one_step`, `move_gains`' five values
    come first, scored by the same tables (one path-loss computation for all)."""
    from uavctl.netmodel.reward import relative_change

    rates = _rates_alone(spec, uav_xy_m, ue_xy_m, distances_m)
    change = relative_change(rates[..., STAY : STAY + 1], rates[..., len(MOVES) :])
    far = np.clip(100.0 * change / PROBE_GAIN_FULL_SCALE_PCT, -1.0, 1.0)
    if not with_one_step:
        return far
    return np.concatenate([_one_step_gains(rates, fleet_scaled=False), far], axis=-1)


@register_encoder
class EgoProbeEncoder(EgoGainEncoder):
    """`ego` v3 and what longer moves would gain: each of the four directions probed at
    `probe_near_steps` and `probe_far_steps` steps on the current UEs, and at the far distance
    on the UEs' forecast (`probe_forecast_instants` ahead). A one-step gain sees only the slope
    where the UAV stands; these see the crowd past a valley (a move whose first steps lose),
    where the one-step policies lose most (docs/dqn.md, "The other windows the guard loses")."""

    name = "ego"
    version = 4
    Params: ClassVar[type] = EgoProbeParams
    summary = "ego v3 + long-move gains in four directions, now and on the forecast (network model)"
    version_without_gains: ClassVar[int | None] = None  # the probes follow the gains

    def components(self, spec: ObservationSpec) -> list[Component]:
        return [
            *super().components(spec),
            Component("probe_gain", 8, -1.0, 1.0),
            Component("probe_gain_forecast", 4, -1.0, 1.0),
        ]

    def encode_past(
        self,
        spec: ObservationSpec,
        uav_xy_m: FloatArray,
        ue_xy_m: FloatArray,
        t: FloatArray,
        ue_past_xy_m: FloatArray,
        lag: FloatArray,
    ) -> FloatArray:
        p, step_m = spec.params, _require_model(spec)
        v2 = EgoMotionEncoder.encode_past(self, spec, uav_xy_m, ue_xy_m, t, ue_past_xy_m, lag)
        near, far = p.probe_near_steps * step_m, p.probe_far_steps * step_m
        ahead = forecast_ue_xy_m(spec, ue_xy_m, ue_past_xy_m, lag, p.probe_forecast_instants)
        return np.concatenate(
            [
                v2,  # then v3's five move gains and the probes, from one set of tables
                probe_gains(spec, uav_xy_m, ue_xy_m, (near, far), with_one_step=True),
                probe_gains(spec, uav_xy_m, ahead, (far,)),
            ],
            axis=-1,
        )


@dataclass(frozen=True)
class EgoSetParams:
    patch_cells: int = 5  # S of each S×S egocentric density patch (three scales)
    fine_cell_m: float = 100.0  # cell side of the fine patch (m): which move gains users
    mid_cell_m: float = 400.0  # of the middle patch: about one UAV's coverage
    coarse_cell_m: float = 1600.0  # of the coarse patch: where the crowds are
    base_cell_m: float = 50.0  # the summed-area table's grid; patch corners snap to it
    density_ref_share_per_km2: float = 0.01  # 1.0 = the uniform density over 100 km²
    edge_cap_m: float = 2000.0  # area-edge distances beyond this read as this
    n_neighbours: int = 8  # K: slots for the nearest other UAVs
    n_gbs: int = 4  # slots for the nearest ground stations
    neighbour_range_m: float = 20000.0  # slots hold only UAVs / GBSs nearer than this


SLOT_FEATURES = 4  # (dx km, dy km, distance km, valid)


def ego_set_layout(params: EgoSetParams) -> tuple[int, int, int]:
    """(own features, UAV slots, GBS slots) of the `ego-set` vector, in that order: own values
    first, then n_neighbours·4 and n_gbs·4 slot values (the deep-set network splits it so)."""
    own = 3 * params.patch_cells**2 + 4 + 1
    return own, params.n_neighbours, params.n_gbs


def _summed_area(
    spec: ObservationSpec, base_m: float, ue_xy_m: FloatArray
) -> tuple[NDArray[np.int32], int, int]:
    """(E, U, 2) UEs → (E, ny+1, nx+1) summed-area table of the counts on a base_m grid (row 0
    and column 0 are zeros), ny, nx. UEs on the far edge go into the last cell."""
    n_env = ue_xy_m.shape[0]
    nx = max(1, int(np.ceil(spec.width_m / base_m)))
    ny = max(1, int(np.ceil(spec.height_m / base_m)))
    col = np.clip((ue_xy_m[..., 0] / base_m).astype(np.int64), 0, nx - 1)
    row = np.clip((ue_xy_m[..., 1] / base_m).astype(np.int64), 0, ny - 1)
    flat = (row * nx + col + (np.arange(n_env) * nx * ny)[:, None]).ravel()
    counts = np.bincount(flat, minlength=n_env * nx * ny).reshape(n_env, ny, nx)
    # int32 (exact up to 2^31 UEs): half the memory traffic of int64 in the two scans
    sat = np.zeros((n_env, ny + 1, nx + 1), np.int32)
    rows = np.cumsum(counts.astype(np.int32), axis=1, dtype=np.int32)
    np.cumsum(rows, axis=2, dtype=np.int32, out=sat[:, 1:, 1:])
    return sat, ny, nx


def _sat_patch(
    sat: NDArray[np.int32], ny: int, nx: int, base_m: float, cells: int, cell_m: float,
    uav_xy_m: FloatArray,
) -> FloatArray:  # fmt: skip
    """(E, M, S²) UE counts of the S×S cells of `cell_m` centred on each UAV, row-major from its
    lower-left, from the summed-area table (outside the area: 0)."""
    n_env, m = uav_xy_m.shape[:2]
    k = max(1, round(cell_m / base_m))  # cell side in base cells
    # lower-left corner of the patch, snapped to the base grid
    x0 = np.round(uav_xy_m[..., 0] / base_m - cells * k / 2.0).astype(np.int64)
    y0 = np.round(uav_xy_m[..., 1] / base_m - cells * k / 2.0).astype(np.int64)
    edges = np.arange(cells + 1) * k
    xs = np.clip(x0[..., None] + edges, 0, nx)  # (E, M, S+1)
    ys = np.clip(y0[..., None] + edges, 0, ny)
    e = np.arange(n_env)[:, None, None, None]
    corner = sat[e, ys[..., :, None], xs[..., None, :]]  # (E, M, S+1, S+1)
    c = corner
    counts = c[..., 1:, 1:] - c[..., :-1, 1:] - c[..., 1:, :-1] + c[..., :-1, :-1]
    return counts.reshape(n_env, m, cells * cells).astype(np.float64)


def _nearest_slots(
    own_xy_m: FloatArray, other_xy_m: FloatArray, k: int, range_m: float, exclude_self: bool
) -> FloatArray:
    """(E, M, 2) UAVs, (E, N, 2) others → (E, M, k·4) slots (dx, dy, d in km, valid), nearest
    first; zeros and valid = 0 where fewer than k others lie within `range_m`."""
    n_env, m = own_xy_m.shape[:2]
    out = np.zeros((n_env, m, k, SLOT_FEATURES))
    n_other = other_xy_m.shape[1]
    if n_other == 0 or k == 0:
        return out.reshape(n_env, m, k * SLOT_FEATURES)
    delta = other_xy_m[:, None, :, :] - own_xy_m[:, :, None, :]  # (E, M, N, 2)
    dist = np.hypot(delta[..., 0], delta[..., 1])
    if exclude_self:
        dist = dist + np.where(np.eye(m, n_other, dtype=bool), np.inf, 0.0)
    take = min(k, n_other)
    order = np.argsort(dist, axis=-1, kind="stable")[..., :take]
    d = np.take_along_axis(dist, order, axis=-1)
    dxy = np.take_along_axis(delta, order[..., None], axis=2)
    valid = d < range_m
    out[..., :take, 0:2] = np.where(valid[..., None], dxy / 1000.0, 0.0)
    out[..., :take, 2] = np.where(valid, d / 1000.0, 0.0)
    out[..., :take, 3] = valid
    return out.reshape(n_env, m, k * SLOT_FEATURES)


@register_encoder
class EgoSetEncoder(Encoder):
    """Fleet- and area-agnostic: densities in share per km² at three scales around the UAV,
    edge distances and neighbour / GBS offsets in km, the phase. See the module docstring."""

    name = "ego-set"
    version = 1
    Params: ClassVar[type] = EgoSetParams
    summary = "metres around the UAV: 3-scale UE density, edges, phase, nearest UAV/GBS slots"
    uses_gbs = True
    fleet_agnostic = True

    def components(self, spec: ObservationSpec) -> list[Component]:
        p = spec.params
        s2 = p.patch_cells**2
        top = float(np.log1p(1e6 / p.fine_cell_m**2 / p.density_ref_share_per_km2))
        far = p.neighbour_range_m / 1000.0
        return [
            Component("ue_density_fine", s2, 0.0, top),
            Component("ue_density_mid", s2, 0.0, top),
            Component("ue_density_coarse", s2, 0.0, top),
            Component("edge_km", 4, 0.0, p.edge_cap_m / 1000.0),
            Component("phase", 1, -1.0, 1.0),
            Component("uav_slots", p.n_neighbours * SLOT_FEATURES, -far, far),
            Component("gbs_slots", p.n_gbs * SLOT_FEATURES, -far, far),
        ]

    def encode(
        self, spec: ObservationSpec, uav_xy_m: FloatArray, ue_xy_m: FloatArray, t: FloatArray
    ) -> FloatArray:
        p = spec.params
        n_env, m = uav_xy_m.shape[:2]
        n_ue = ue_xy_m.shape[1]
        sat, ny, nx = _summed_area(spec, p.base_cell_m, ue_xy_m)
        parts = []
        for cell_m in (p.fine_cell_m, p.mid_cell_m, p.coarse_cell_m):
            counts = _sat_patch(sat, ny, nx, p.base_cell_m, p.patch_cells, cell_m, uav_xy_m)
            snapped_m = max(1, round(cell_m / p.base_cell_m)) * p.base_cell_m
            share_per_km2 = counts / max(n_ue, 1) / (snapped_m * snapped_m / 1e6)
            parts.append(np.log1p(share_per_km2 / p.density_ref_share_per_km2))
        x, y = uav_xy_m[..., 0], uav_xy_m[..., 1]
        edges = np.stack([x, spec.width_m - x, y, spec.height_m - y], axis=-1)
        parts.append(np.clip(edges, 0.0, p.edge_cap_m) / 1000.0)
        parts.append(_bcast(_phase(spec, t)[:, None], m))
        parts.append(_nearest_slots(uav_xy_m, uav_xy_m, p.n_neighbours, p.neighbour_range_m, True))
        gbs = np.broadcast_to(
            np.asarray(spec.gbs_xy_m, dtype=np.float64).reshape(1, -1, 2),
            (n_env, len(spec.gbs_xy_m), 2),
        )
        parts.append(_nearest_slots(uav_xy_m, gbs, p.n_gbs, p.neighbour_range_m, False))
        return np.concatenate(parts, axis=-1)


@register_encoder
class EgoSetGainEncoder(EgoSetEncoder):
    """`ego-set` v1 and each move's immediate gain (as `ego` v3's, network model), on the paper
    fleet's scale (× M/4), so that a `gain-margin` action filter means the same share of one
    UAV's contribution in any fleet. The v1 network of `dqn-fleet` does not read them: its
    `unread_dim` skips them (`uavctl bundle guard`)."""

    name = "ego-set"
    version = 2
    summary = "ego-set v1 + each move's immediate sum-rate gain, fleet-scaled (network model)"
    uses_network = True
    version_without_gains: ClassVar[int] = 1  # v1's values are this one's first values
    gains_fleet_scaled: ClassVar[bool] = True

    def components(self, spec: ObservationSpec) -> list[Component]:
        return [*super().components(spec), Component("move_gain", 5, -1.0, 1.0)]

    def encode(
        self, spec: ObservationSpec, uav_xy_m: FloatArray, ue_xy_m: FloatArray, t: FloatArray
    ) -> FloatArray:
        own = super().encode(spec, uav_xy_m, ue_xy_m, t)
        gains = move_gains(spec, uav_xy_m, ue_xy_m, fleet_scaled=True)
        return np.concatenate([own, gains], axis=-1)


# --- entry points ------------------------------------------------------------------------------


def _needs_past_ues(spec: ObservationSpec) -> ObservationError:
    return ObservationError(
        f"observation encoding {spec.encoding!r} v{spec.version} reads the UE positions of "
        f"up to {spec.past_instants} instants ago: pass ue_past_xy_m and past_lag_instants "
        "(uavctl.policy.UEHistory keeps them)"
    )


def encode_batch(
    spec: ObservationSpec,
    uav_xy_m: ArrayLike,
    ue_xy_m: ArrayLike,
    instant: ArrayLike,
    ue_past_xy_m: ArrayLike | None = None,
    past_lag_instants: ArrayLike | None = None,
) -> NDArray[np.float32]:
    """(E, M, 2) UAVs, (E, U, 2) UEs and (E,) instants → (E, M, obs_dim) float32.

    An encoder that reads the UEs' recent motion (`spec.past_instants > 0`) also needs their
    positions (E, U, 2) of `past_lag_instants` (E,) instants ago (0 where none is known yet)."""
    uav = np.asarray(uav_xy_m, dtype=np.float64)
    fleet_ok = spec.encoder.fleet_agnostic and uav.ndim == 3 and uav.shape[1] >= 1
    if uav.ndim != 3 or (uav.shape[1:] != (spec.n_uavs, 2) and not fleet_ok) or uav.shape[2] != 2:
        raise ObservationError(
            f"UAV positions must be (E, {spec.n_uavs}, 2) for this policy, got {uav.shape}"
        )
    n_env = uav.shape[0]
    ue = np.asarray(ue_xy_m, dtype=np.float64)
    if spec.encoder.uses_ues and (ue.ndim != 3 or ue.shape[0] != n_env or ue.shape[2] != 2):
        raise ObservationError(f"UE positions must be (E, U, 2), got {ue.shape}")
    t = np.broadcast_to(np.asarray(instant, dtype=np.float64), (n_env,))
    if spec.past_instants == 0:
        return spec.encoder.encode(spec, uav, ue, t).astype(np.float32)
    if ue_past_xy_m is None or past_lag_instants is None:
        raise _needs_past_ues(spec)
    past = np.asarray(ue_past_xy_m, dtype=np.float64)
    if past.shape != ue.shape:
        raise ObservationError(
            f"past UE positions must be {ue.shape} like the UEs, got {past.shape}"
        )
    lag = np.broadcast_to(np.asarray(past_lag_instants, dtype=np.float64), (n_env,))
    if np.any(lag < 0) or np.any(lag > spec.past_instants):
        raise ObservationError(
            f"past_lag_instants must be in 0..{spec.past_instants}, got {lag.tolist()}"
        )
    return spec.encoder.encode_past(spec, uav, ue, t, past, lag).astype(np.float32)


def encode_observation(
    spec: ObservationSpec,
    uav_xy_m: ArrayLike,
    ue_xy_m: ArrayLike,
    instant: int,
    ue_past_xy_m: ArrayLike | None = None,
    past_lag_instants: int | None = None,
) -> NDArray[np.float32]:
    """(M, 2) UAV positions (reported or simulated), (U, 2) UEs, instant t → (M, obs_dim); a
    motion-aware encoder also takes the UEs of `past_lag_instants` instants ago (U, 2)."""
    uav = np.asarray(uav_xy_m, dtype=np.float64)[..., :2]  # reported (x, y, z): drop z
    ue = np.asarray(ue_xy_m, dtype=np.float64)[..., :2]
    if ue_past_xy_m is None or past_lag_instants is None:
        return encode_batch(spec, uav[None], ue[None], np.array([instant]))[0]
    past = np.asarray(ue_past_xy_m, dtype=np.float64)[..., :2]
    return encode_batch(
        spec, uav[None], ue[None], np.array([instant]), past[None], np.array([past_lag_instants])
    )[0]


class UEHistory:
    """The UE snapshots of the last instants, for encoders that read the UEs' motion.

    `push(instant, ue)` each instant (a repeated instant is ignored; an earlier one starts a
    new run), then `past(instant)` → (UEs of `lag` instants ago, lag), lag ≤ `lag_instants`
    and 0 when no earlier snapshot is known; `encode` does both and encodes. The UEs must keep
    their order between instants."""

    def __init__(self, lag_instants: int) -> None:
        self.lag_instants = int(lag_instants)
        self._snapshots: dict[int, FloatArray] = {}

    def push(self, instant: int, ue_xy_m: ArrayLike) -> None:
        instant = int(instant)
        if self._snapshots and instant < max(self._snapshots):
            self._snapshots.clear()  # an earlier instant: a new run
        if instant in self._snapshots:
            return
        self._snapshots[instant] = np.array(ue_xy_m, dtype=np.float64)[..., :2]
        for k in [k for k in self._snapshots if k < instant - self.lag_instants]:
            del self._snapshots[k]

    def past(self, instant: int) -> tuple[FloatArray, int]:
        instant = int(instant)
        known = sorted(k for k in self._snapshots if instant - self.lag_instants <= k <= instant)
        if not known:
            raise ObservationError(
                f"UEHistory: no UE snapshot from the {self.lag_instants} instants up to "
                f"instant {instant}"
            )
        oldest = known[0]
        return self._snapshots[oldest], instant - oldest

    def encode(
        self, spec: ObservationSpec, uav_xy_m: ArrayLike, ue_xy_m: ArrayLike, instant: int
    ) -> NDArray[np.float32]:
        """`encode_observation` at `instant` for a run seen instant by instant: the snapshot is
        pushed and, for a motion-aware encoder, the past UEs taken from here."""
        if spec.past_instants == 0:
            return encode_observation(spec, uav_xy_m, ue_xy_m, instant)
        self.push(instant, ue_xy_m)
        past, lag = self.past(instant)
        return encode_observation(spec, uav_xy_m, ue_xy_m, instant, past, lag)


# name -> the versions this code can encode (kept for callers of the old constant)
KNOWN_ENCODINGS: dict[str, tuple[int, ...]] = known_encodings()

__all__ = [
    "ENCODERS",
    "KNOWN_ENCODINGS",
    "Component",
    "Encoder",
    "ObservationError",
    "ObservationSpec",
    "UEHistory",
    "encode_batch",
    "encode_observation",
    "encoder_parameter_names",
    "get_encoder",
    "known_encodings",
    "observation_space",
    "register_encoder",
]
