"""Observation encoders shared by training and the controller (runtime code, numpy only).

The controller builds observations from *reported* positions, so the encoders live here and not
in `uavctl.train`. Every encoder maps the same inputs to one row per UAV:

    encode_observation(spec, uav_xy_m (M, 2), ue_xy_m (U, 2), instant) -> (M, obs_dim) float32

and has a batched form over E episodes, `encode_batch(spec, (E, M, 2), (E, U, 2), (E,))`, which the
batched training environment uses. An encoding is identified by (name, version); a bundle records
both, and the loader refuses a version it does not know, so that changing an encoder means adding
a version, never silently re-reading old weights with new inputs.

Encodings
---------
`xy` v1 (the paper's state s = (x_uav, y_uav)): the UAV's own position, each coordinate mapped
    from [0, W] (or [0, H]) to [−1, 1].
`grid` v1 (preset `dqn-grid`): own position (2), the other UAVs' positions in fleet order
    (2·(M−1)), all mapped to [−1, 1]; a coarse G×G count grid of the UEs over the area as
    log(1 + share·G²) (0 for an empty cell, log 2 for the uniform density; log-scaled so that a
    hot spot holding most UEs stays within a few units); and the instant phase 2·t/(T−1) − 1.
    obs_dim = 2·M + G² + 1.
`grid` v2 (preset `dqn-grid` since v2): v1's values followed by an egocentric P×P UE-count
    patch centred on the UAV (cells of `patch_cell_m`, row-major from the UAV's lower-left, cells
    outside the area count 0), as log(1 + count / expected count of the uniform density). The
    global grid only says where the crowd is; the patch says which of the five moves gains users
    at the 50 m scale of one step. obs_dim = 2·M + G² + 1 + P².
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# name -> the versions this code can encode
KNOWN_ENCODINGS: dict[str, tuple[int, ...]] = {"xy": (1,), "grid": (1, 2)}


class ObservationError(ValueError):
    """Unknown encoding/version or inputs of the wrong shape."""


@dataclass(frozen=True)
class ObservationSpec:
    """Everything an encoder needs besides positions: the encoding and the scenario's scales."""

    encoding: str
    version: int
    n_uavs: int
    width_m: float
    height_m: float
    instants: int
    grid_cells: int = 8  # G of the `grid` encoding's UE-count grid (ignored by `xy`)
    patch_cells: int = 7  # P of `grid` v2's egocentric P×P UE-count patch (ignored otherwise)
    patch_cell_m: float = 250.0  # cell side of that patch (m)

    def __post_init__(self) -> None:
        versions = KNOWN_ENCODINGS.get(self.encoding)
        if versions is None:
            raise ObservationError(
                f"unknown observation encoding {self.encoding!r}; known: {sorted(KNOWN_ENCODINGS)}"
            )
        if self.version not in versions:
            raise ObservationError(
                f"observation encoding {self.encoding!r} version {self.version} is not known to "
                f"this uavctl (known versions: {list(versions)})"
            )

    @property
    def obs_dim(self) -> int:
        if self.encoding == "xy":
            return 2
        base = 2 * self.n_uavs + self.grid_cells**2 + 1
        return base + (self.patch_cells**2 if self.version >= 2 else 0)

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        if self.encoding != "grid" or self.version < 2:  # v1 bundles keep their exact fields
            out.pop("patch_cells")
            out.pop("patch_cell_m")
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ObservationSpec:
        return cls(
            encoding=str(data["encoding"]),
            version=int(data["version"]),
            n_uavs=int(data["n_uavs"]),
            width_m=float(data["width_m"]),
            height_m=float(data["height_m"]),
            instants=int(data["instants"]),
            grid_cells=int(data.get("grid_cells", 8)),
            patch_cells=int(data.get("patch_cells", 7)),
            patch_cell_m=float(data.get("patch_cell_m", 250.0)),
        )

    @classmethod
    def for_scenario(
        cls,
        encoding: str,
        version: int,
        scenario: Any,
        grid_cells: int = 8,
        patch_cells: int = 7,
        patch_cell_m: float = 250.0,
    ) -> ObservationSpec:
        """Spec with the normalisation taken from a `Scenario`."""
        return cls(
            encoding,
            version,
            scenario.n_uavs,
            scenario.width_m,
            scenario.height_m,
            scenario.instants,
            grid_cells,
            patch_cells,
            patch_cell_m,
        )


def _scaled_xy(spec: ObservationSpec, xy_m: FloatArray) -> FloatArray:
    scale = np.array([spec.width_m, spec.height_m])
    return 2.0 * xy_m / scale - 1.0


def _ue_count_grid(spec: ObservationSpec, ue_xy_m: FloatArray) -> FloatArray:
    """(E, U, 2) UEs → (E, G²) log(1 + share·G²), cells row-major from (0, 0)."""
    n_env, n_ue = ue_xy_m.shape[:2]
    g = spec.grid_cells
    col = np.clip((ue_xy_m[..., 0] / spec.width_m * g).astype(np.int64), 0, g - 1)
    row = np.clip((ue_xy_m[..., 1] / spec.height_m * g).astype(np.int64), 0, g - 1)
    flat = row * g + col + (np.arange(n_env) * g * g)[:, None]
    counts = np.bincount(flat.ravel(), minlength=n_env * g * g).reshape(n_env, g * g)
    return np.log1p(counts * (g * g / max(n_ue, 1)))


def _ue_patch(spec: ObservationSpec, uav_xy_m: FloatArray, ue_xy_m: FloatArray) -> FloatArray:
    """(E, M, 2) UAVs, (E, U, 2) UEs → (E, M, P²) egocentric log-count patch per UAV."""
    n_env, m = uav_xy_m.shape[:2]
    n_ue = ue_xy_m.shape[1]
    p, c = spec.patch_cells, spec.patch_cell_m
    rel = (ue_xy_m[:, None, :, :] - uav_xy_m[:, :, None, :]) / c + p / 2.0  # (E, M, U, 2)
    cell = np.floor(rel).astype(np.int64)
    inside = np.all((cell >= 0) & (cell < p), axis=-1)
    flat = cell[..., 1] * p + cell[..., 0] + (np.arange(n_env * m) * p * p).reshape(n_env, m, 1)
    counts = np.bincount(flat[inside], minlength=n_env * m * p * p).reshape(n_env, m, p * p)
    expected = max(n_ue, 1) * c * c / (spec.width_m * spec.height_m)
    return np.log1p(counts / expected)


def encode_batch(
    spec: ObservationSpec, uav_xy_m: ArrayLike, ue_xy_m: ArrayLike, instant: ArrayLike
) -> NDArray[np.float32]:
    """(E, M, 2) UAVs, (E, U, 2) UEs and (E,) instants → (E, M, obs_dim) float32."""
    uav = np.asarray(uav_xy_m, dtype=np.float64)
    if uav.ndim != 3 or uav.shape[1:] != (spec.n_uavs, 2):
        raise ObservationError(
            f"UAV positions must be (E, {spec.n_uavs}, 2) for this policy, got {uav.shape}"
        )
    n_env, m = uav.shape[:2]
    own = _scaled_xy(spec, uav)  # (E, M, 2)
    if spec.encoding == "xy":
        return own.astype(np.float32)
    ue = np.asarray(ue_xy_m, dtype=np.float64)
    if ue.ndim != 3 or ue.shape[0] != n_env or ue.shape[2] != 2:
        raise ObservationError(f"UE positions must be (E, U, 2), got {ue.shape}")
    t = np.broadcast_to(np.asarray(instant, dtype=np.float64), (n_env,))
    # others in fleet order, skipping self: row j lists UAVs 0..j−1, j+1..M−1
    others_idx = np.array([[k for k in range(m) if k != j] for j in range(m)], dtype=np.int64)
    others = own[:, others_idx, :].reshape(n_env, m, 2 * (m - 1))
    grid = _ue_count_grid(spec, ue)  # (E, G²)
    phase = 2.0 * t / max(spec.instants - 1, 1) - 1.0
    parts = [
        own,
        others,
        np.broadcast_to(grid[:, None, :], (n_env, m, grid.shape[1])),
        np.broadcast_to(phase[:, None, None], (n_env, m, 1)),
    ]
    if spec.version >= 2:
        parts.append(_ue_patch(spec, uav, ue))
    out = np.concatenate(parts, axis=-1)
    return out.astype(np.float32)


def encode_observation(
    spec: ObservationSpec, uav_xy_m: ArrayLike, ue_xy_m: ArrayLike, instant: int
) -> NDArray[np.float32]:
    """(M, 2) UAV positions (reported or simulated), (U, 2) UEs, instant t → (M, obs_dim)."""
    uav = np.asarray(uav_xy_m, dtype=np.float64)[..., :2]  # reported (x, y, z): drop z
    ue = np.asarray(ue_xy_m, dtype=np.float64)[..., :2]
    return encode_batch(spec, uav[None], ue[None], np.array([instant]))[0]


__all__ = [
    "KNOWN_ENCODINGS",
    "ObservationError",
    "ObservationSpec",
    "encode_batch",
    "encode_observation",
]
