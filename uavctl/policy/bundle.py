"""Policy bundles: `policies/NAME/{policy.json, weights.safetensors[, policy.onnx]}`.

A bundle is everything the controller needs to act, with no training code and no pickles:

- `weights.safetensors`: per-agent MLP weights `layers.{i}.weight` (A, in, out) and
  `layers.{i}.bias` (A, out), float32. A = number of agents (one DQN per UAV). A merged
  ensemble of K members (`uavctl bundle merge`) stores each hidden layer as its diagonal blocks
  `layers.{i}.weight_blocks` (A, K, in/K, out/K) instead (policy.json `weights.hidden_blocks`
  = K): the zeros around them are not stored, and loading rebuilds the dense layer exactly.
- `policy.json`: format + version, network constructor args, observation spec (encoding, version,
  normalisation), action table, step length, number of UAVs, scenario name + content hash,
  training settings, package versions, results (sum rate reached, ratios), initial UAV positions,
  the command that produced it, and the SHA-256 of the weights file.

Fleet-agnostic bundles (network kind `deep-set`, `uavctl.policy.deepset`; observation `ego-set`)
hold one network shared by every UAV (tensors `{part}.{i}.weight|bias`), no ONNX form, and
`trained_ranges` {n_uavs, n_ues, area_side_m: [min, max]}: `check_compatible` refuses a scenario
outside them, naming the field and value, where a fleet-specific bundle refuses another fleet
size.

`load_bundle(path)` validates all of it and answers `act(observations (M, obs_dim)) -> (M,)`
greedily in numpy (≈ µs for these small nets, so no torch at run time). `save_bundle` writes into
a temporary sibling directory and renames it into place, so a reader never sees half a bundle.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavctl.netmodel.mobility import MOVE_NAMES, MOVES
from uavctl.policy.action_filter import ActionFilterError, GainMargin
from uavctl.policy.deepset import DeepSetSpec
from uavctl.policy.observation import ObservationError, ObservationSpec
from uavctl.policy.route_prior import RoutePrior, RoutePriorError
from uavctl.policy.ue_forecast import UEForecast, UEForecastError

BUNDLE_FORMAT = "uavctl-policy"
BUNDLE_FORMAT_VERSION = 1
POLICY_JSON = "policy.json"
WEIGHTS_FILE = "weights.safetensors"
ONNX_FILE = "policy.onnx"
TRAINING_SCALARS_FILE = "training_scalars.csv"  # the training curve, when the bundle ships it
ACTIVATIONS = ("relu", "tanh")
RANGE_FIELDS = ("n_uavs", "n_ues", "area_side_m")  # trained_ranges of a fleet-agnostic bundle


class BundleError(ValueError):
    """A policy bundle is missing, corrupt, or does not fit the scenario in use."""


def action_table() -> list[dict[str, Any]]:
    """The five moves of the paper in action-index order, as unit (dx, dy) steps."""
    return [
        {"index": i, "name": name, "dx": float(MOVES[i, 0]), "dy": float(MOVES[i, 1])}
        for i, name in enumerate(MOVE_NAMES)
    ]


@dataclass(frozen=True)
class NetworkSpec:
    """Constructor arguments of the per-agent MLP (also those of `uavctl.train.dqn.AgentMLPs`)."""

    n_agents: int
    obs_dim: int
    hidden_sizes: tuple[int, ...]
    n_actions: int = 5
    activation: str = "relu"

    def layer_shapes(self) -> list[tuple[int, int]]:
        sizes = [self.obs_dim, *self.hidden_sizes, self.n_actions]
        return list(itertools.pairwise(sizes))

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": "per-agent-mlp",
            "n_agents": self.n_agents,
            "obs_dim": self.obs_dim,
            "hidden_sizes": list(self.hidden_sizes),
            "n_actions": self.n_actions,
            "activation": self.activation,
        }


def mlp_forward(
    weights: list[tuple[NDArray[np.float32], NDArray[np.float32]]],
    activation: str,
    obs: NDArray[np.float32],
) -> NDArray[np.float32]:
    """Per-agent MLP in numpy: obs (A, B, in) → Q (A, B, out)."""
    h = obs
    last = len(weights) - 1
    for i, (w, b) in enumerate(weights):
        h = np.matmul(h, w) + b[:, None, :]
        if i < last:
            h = np.maximum(h, 0.0) if activation == "relu" else np.tanh(h)
    return h


@dataclass(frozen=True)
class BlockMLP:
    """A merged ensemble's MLP (`uavctl bundle merge`) kept as its K members' blocks: the hidden
    layers hold only the (A, K, H, H) diagonal blocks, not the (A, K·H, K·H) zeros around them,
    so a decision reads 1/K of those weights. First and last layers are the dense ones."""

    first: tuple[NDArray[np.float32], NDArray[np.float32]]  # (A, D, K·H), (A, K·H)
    hidden: tuple[tuple[NDArray[np.float32], NDArray[np.float32]], ...]  # (A, K, H, H), (A, K, H)
    last: tuple[NDArray[np.float32], NDArray[np.float32]]  # (A, K·H, n_actions), (A, n_actions)
    n_members: int

    @classmethod
    def from_weights(
        cls, weights: list[tuple[NDArray[np.float32], NDArray[np.float32]]], n_members: int
    ) -> BlockMLP | None:
        """The blocks, or None unless every hidden layer is K equal blocks with exact zeros
        outside them (a bundle fine-tuned after merging is dense again)."""
        k = int(n_members)
        if k < 2 or len(weights) < 3:
            return None
        hidden = []
        for w, b in weights[1:-1]:
            n_agents, rows, cols = w.shape
            if rows % k or cols % k:
                return None
            h_in, h_out = rows // k, cols // k
            blocks = w.reshape(n_agents, k, h_in, k, h_out)
            diagonal = blocks[:, np.arange(k), :, np.arange(k), :]  # (K, A, H_in, H_out)
            outside = blocks.copy()
            outside[:, np.arange(k), :, np.arange(k), :] = 0.0
            if np.any(outside):
                return None  # something outside the blocks
            hidden.append(
                (
                    np.ascontiguousarray(diagonal.transpose(1, 0, 2, 3)),
                    np.ascontiguousarray(b.reshape(n_agents, k, h_out)),
                )
            )
        return cls(weights[0], tuple(hidden), weights[-1], k)

    def forward(self, activation: str, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """obs (A, B, D) → Q (A, B, n_actions), as `mlp_forward` on the dense weights."""

        def act(x: NDArray[np.float32]) -> NDArray[np.float32]:
            return np.maximum(x, 0.0) if activation == "relu" else np.tanh(x)

        n_agents, batch = obs.shape[:2]
        w, b = self.first
        h = act(np.matmul(obs, w) + b[:, None, :])  # (A, B, K·H)
        for w, b in self.hidden:
            k, h_in = w.shape[1], w.shape[2]
            x = h.reshape(n_agents, batch, k, h_in).transpose(0, 2, 1, 3)  # (A, K, B, H)
            h = act(np.matmul(x, w) + b[:, :, None, :]).transpose(0, 2, 1, 3)
            h = h.reshape(n_agents, batch, -1)
        w, b = self.last
        return np.matmul(h, w) + b[:, None, :]


@dataclass
class PolicyBundle:
    """A loaded bundle: `act()` for the controller, metadata for records and online learning."""

    path: Path | None
    network: NetworkSpec | DeepSetSpec
    observation: ObservationSpec
    # per-agent MLP: [(w, b)] per layer; deep set: tensor name → array
    weights: Any
    metadata: dict[str, Any] = field(default_factory=dict)
    # moves the greedy choice may pick from (`uavctl.policy.action_filter`); None: all five
    action_filter: GainMargin | None = None
    # where the policy sees the UEs (`uavctl.policy.ue_forecast`); None: where they are
    ue_forecast: UEForecast | None = None
    # a planned route flown where the crowd keeps to its schedule (`uavctl.policy.route_prior`)
    route_prior: RoutePrior | None = None
    # a merged ensemble's blocks (`BlockMLP`), valid while `weights` is the list they came from
    _blocks: tuple[Any, BlockMLP] | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        members = (self.metadata.get("ensemble") or {}).get("members")
        if isinstance(self.network, NetworkSpec) and isinstance(members, list):
            blocks = BlockMLP.from_weights(self.weights, len(members))
            self._blocks = None if blocks is None else (self.weights, blocks)

    @property
    def fleet_agnostic(self) -> bool:
        """One network for any fleet (deep set): no fixed fleet size, trained ranges instead."""
        return isinstance(self.network, DeepSetSpec)

    @property
    def n_uavs(self) -> int:
        if isinstance(self.network, DeepSetSpec):
            raise BundleError(
                f"{self._where()}: a fleet-agnostic bundle has no fixed fleet size "
                f"(trained_ranges.n_uavs = {self.trained_ranges.get('n_uavs')})"
            )
        return self.network.n_agents

    @property
    def trained_ranges(self) -> dict[str, list[float]]:
        """{n_uavs, n_ues, area_side_m: [min, max]} of a fleet-agnostic bundle ({} otherwise)."""
        return dict(self.metadata.get("trained_ranges") or {})

    def observation_for(self, scenario: Any) -> ObservationSpec:
        """The observation spec to encode with on `scenario`: a fleet-agnostic bundle's encoder
        bound to the scenario's fleet, area, horizon and ground stations; else its own, with
        the scenario's network model where the encoder scores moves (`ego` v3)."""
        if self.fleet_agnostic:
            return self.observation.bind(scenario)
        return self.observation.with_scenario_model(scenario)

    def torch_policy(self, device: str = "auto") -> Any:
        """The fleet-agnostic network as a torch module on `device` (auto: CUDA when present)."""
        from uavctl.policy.deepset import TorchFleetPolicy

        if not isinstance(self.network, DeepSetSpec):
            raise BundleError(f"{self._where()}: only a deep-set bundle has the torch path")
        return TorchFleetPolicy(
            self.network, self.weights, device, action_filter=self.action_filter
        )

    @property
    def step_m(self) -> float:
        return float(self.metadata["step_m"])

    @property
    def moves(self) -> NDArray[np.float64]:
        """(5, 2) unit moves (dx, dy) in action-index order."""
        return np.array([[a["dx"], a["dy"]] for a in self.metadata["actions"]], dtype=np.float64)

    @property
    def initial_uav_xy_m(self) -> NDArray[np.float64] | None:
        init = self.metadata.get("initial_uav_xy_m")
        return None if init is None else np.asarray(init, dtype=np.float64)

    @property
    def training_settings(self) -> dict[str, Any]:
        """The full training dataclass as saved (`uavctl.train.dqn.Args(**...)` rebuilds it)."""
        return dict(self.metadata.get("training", {}))

    def q_values(self, observations: ArrayLike) -> NDArray[np.float32]:
        """(M, obs_dim) one row per UAV → (M, n_actions) Q-values of each UAV's own DQN."""
        obs = np.asarray(observations, dtype=np.float32)
        if isinstance(self.network, DeepSetSpec):
            if obs.ndim != 2 or obs.shape[1] != self.network.obs_dim:
                raise BundleError(
                    f"{self._where()}: observations must be (UAVs, {self.network.obs_dim}), "
                    f"got {obs.shape}"
                )
            return self.network.forward_numpy(self.weights, obs)
        if obs.shape != (self.network.n_agents, self.network.obs_dim):
            raise BundleError(
                f"{self._where()}: observations must be ({self.network.n_agents}, "
                f"{self.network.obs_dim}) (UAVs, obs_dim), got {obs.shape}"
            )
        if self._blocks is not None and self._blocks[0] is self.weights:
            return self._blocks[1].forward(self.network.activation, obs[:, None, :])[:, 0, :]
        return mlp_forward(self.weights, self.network.activation, obs[:, None, :])[:, 0, :]

    def act(self, observations: ArrayLike) -> NDArray[np.int64]:
        """Greedy action index per UAV → (M,); `moves[a] * step_m` is the displacement. With
        an `action_filter`, greedy among the moves it allows. Stateless: a bundle with a UE
        forecast, a motion history or a route prior acts as it was measured only through
        `uavctl.policy.observer.BundleObserver.act`, which keeps them over a run."""
        q = self.q_values(observations)
        if self.action_filter is not None:
            return self.action_filter.choose(q, np.asarray(observations, dtype=np.float32))
        return np.argmax(q, axis=1).astype(np.int64)

    def check_compatible(
        self,
        n_uavs: int,
        obs_dim: int | None = None,
        n_ues: int | None = None,
        area_m: tuple[float, float] | None = None,
    ) -> None:
        """Refuse a scenario with another fleet size / observation size than the bundle's; a
        fleet-agnostic bundle refuses a fleet, UE count or area side outside `trained_ranges`."""
        if isinstance(self.network, DeepSetSpec):
            self._check_ranges(n_uavs, n_ues, area_m)
            if obs_dim is not None and obs_dim != self.network.obs_dim:
                raise BundleError(
                    f"{self._where()}: field network.obs_dim = {self.network.obs_dim}, but the "
                    f"scenario's observation has {obs_dim} values"
                )
            return
        if n_uavs != self.network.n_agents:
            raise BundleError(
                f"{self._where()}: field n_uavs = {self.network.n_agents}, but the scenario in "
                f"use has {n_uavs} UAVs"
            )
        if obs_dim is not None and obs_dim != self.network.obs_dim:
            raise BundleError(
                f"{self._where()}: field network.obs_dim = {self.network.obs_dim}, but the "
                f"scenario's observation has {obs_dim} values"
            )

    def _check_ranges(
        self, n_uavs: int, n_ues: int | None, area_m: tuple[float, float] | None
    ) -> None:
        ranges = self.trained_ranges
        asked: list[tuple[str, float, str]] = [("n_uavs", n_uavs, "UAVs")]
        if n_ues is not None:
            asked.append(("n_ues", n_ues, "UEs"))
        if area_m is not None:
            asked += [("area_side_m", float(side), "m area side") for side in area_m]
        for key, value, unit in asked:
            lo, hi = ranges[key]
            if not lo <= value <= hi:
                raise BundleError(
                    f"{self._where()}: field trained_ranges.{key} = [{lo:g}, {hi:g}], but the "
                    f"scenario in use has {value:g} {unit}: outside what this policy was trained "
                    "on"
                )

    def _where(self) -> str:
        return str(self.path / POLICY_JSON) if self.path else "<policy bundle>"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_bundle(
    out_dir: str | Path,
    network: NetworkSpec | DeepSetSpec,
    observation: ObservationSpec,
    weights: Any,
    metadata: dict[str, Any],
    write_onnx: bool = False,
    extra_files: dict[str, bytes] | None = None,
) -> Path:
    """Write a bundle atomically (temp dir + rename) and return its path.

    `metadata` supplies the free-form fields (scenario, training, results, command, …); the
    structural fields (format, network, observation, actions, n_uavs, weights hash) are set here.
    `extra_files` (name → content, e.g. the training curve) go in beside them, listed by hash.
    A deep-set `network` takes `weights` as tensor name → array and `metadata["trained_ranges"]`.
    """
    from safetensors.numpy import save_file

    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        tensors: dict[str, NDArray[np.float32]] = {}
        blocks: BlockMLP | None = None  # a merged ensemble's hidden layers, stored as blocks
        if isinstance(network, DeepSetSpec):
            if write_onnx:
                raise ValueError("deep-set bundles have no ONNX form (numpy and torch paths)")
            _check_ranges_field(metadata.get("trained_ranges"), "metadata")
            for name in network.tensor_shapes():
                tensors[name] = np.ascontiguousarray(weights[name], dtype=np.float32)
        else:
            members = (metadata.get("ensemble") or {}).get("members")
            blocks = (
                BlockMLP.from_weights(list(weights), len(members))
                if isinstance(members, list)
                else None
            )
            for i, (w, b) in enumerate(weights):
                if blocks is not None and 0 < i < len(weights) - 1:
                    tensors[f"layers.{i}.weight_blocks"] = blocks.hidden[i - 1][0]
                else:
                    tensors[f"layers.{i}.weight"] = np.ascontiguousarray(w, dtype=np.float32)
                tensors[f"layers.{i}.bias"] = np.ascontiguousarray(b, dtype=np.float32)
        save_file(tensors, str(tmp / WEIGHTS_FILE))
        stored = {"hidden_blocks": blocks.n_members} if blocks is not None else {}
        doc: dict[str, Any] = {
            "format": BUNDLE_FORMAT,
            "format_version": BUNDLE_FORMAT_VERSION,
            "name": out.name,
            **metadata,
            "network": network.to_json(),
            "observation": observation.to_json(),
            "actions": action_table(),
            "n_uavs": None if isinstance(network, DeepSetSpec) else network.n_agents,
            "weights": {"file": WEIGHTS_FILE, "sha256": _sha256(tmp / WEIGHTS_FILE), **stored},
        }
        if write_onnx:
            from uavctl.policy.onnx_export import write_onnx as _write_onnx

            assert isinstance(network, NetworkSpec)  # a deep set was refused above
            _write_onnx(tmp / ONNX_FILE, network, weights)
            doc["onnx"] = {"file": ONNX_FILE, "sha256": _sha256(tmp / ONNX_FILE)}
        for name, content in (extra_files or {}).items():
            if Path(name).name != name or name in (POLICY_JSON, WEIGHTS_FILE, ONNX_FILE):
                raise ValueError(f"extra bundle file {name!r}: must be a plain, unused file name")
            (tmp / name).write_bytes(content)
            doc.setdefault("files", {})[name] = {"sha256": _sha256(tmp / name)}
        (tmp / POLICY_JSON).write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
        for p in tmp.iterdir():
            os.chmod(p, 0o644)
        os.chmod(tmp, 0o755)
        if out.exists():
            # rename the old bundle aside first so that the swap is two renames, never a copy
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            old.rmdir()
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _check_ranges_field(ranges: Any, where: str) -> None:
    if not isinstance(ranges, dict):
        raise BundleError(f"{where}: field trained_ranges must be an object, got {ranges!r}")
    for key in RANGE_FIELDS:
        value = ranges.get(key)
        ok = (
            isinstance(value, list)
            and len(value) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            and 0 < value[0] <= value[1]
        )
        if not ok:
            raise BundleError(
                f"{where}: field trained_ranges.{key} = {value!r} must be [min, max] with "
                "0 < min ≤ max"
            )


def _field(doc: dict[str, Any], key: str, where: str, kind: type | tuple[type, ...]) -> Any:
    if key not in doc:
        raise BundleError(f"{where}: missing field {key!r}")
    value = doc[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is int):
        raise BundleError(f"{where}: field {key} = {value!r} has the wrong type")
    return value


def _observation_field(doc: dict[str, Any], where: str) -> ObservationSpec:
    """The bundle's `observation`, or a BundleError naming the field."""
    try:
        return ObservationSpec.from_json(_field(doc, "observation", where, dict))
    except ObservationError as exc:
        raise BundleError(f"{where}: field observation: {exc}") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise BundleError(f"{where}: field observation is malformed: {exc!r}") from None


def _action_filter_field(
    doc: dict[str, Any], observation: ObservationSpec, where: str, network: Any = None
) -> GainMargin | None:
    """The bundle's `action_filter` (absent or null: none), or a BundleError naming it."""
    data = doc.get("action_filter")
    if data is None:
        return None
    try:
        action_filter = GainMargin.from_json(data, observation)
    except ActionFilterError as exc:
        raise BundleError(f"{where}: {exc}") from None
    if action_filter.max_scored_links is not None and not gains_unread(network, action_filter):
        raise BundleError(
            f"{where}: field action_filter.max_scored_links = {action_filter.max_scored_links} "
            "needs a network that does not read the move gains (a deep set whose unread_dim "
            "covers them): this one would see other inputs where the moves are not scored"
        )
    return action_filter


def _ue_forecast_field(
    doc: dict[str, Any], observation: ObservationSpec, where: str
) -> UEForecast | None:
    """The bundle's `ue_forecast` (absent or null: none), or a BundleError naming it."""
    data = doc.get("ue_forecast")
    if data is None:
        return None
    try:
        forecast = UEForecast.from_json(data)
    except UEForecastError as exc:
        raise BundleError(f"{where}: {exc}") from None
    field = forecast.present_field_unfit(observation.ends_with_move_gains)
    if field is not None:
        raise BundleError(
            f"{where}: field ue_forecast.{field} = 'present' needs an encoding that ends "
            f"with the move gains (ego v3, ego-set v2), not {observation.encoding!r} "
            f"v{observation.version}"
        )
    return forecast


def _route_prior_field(
    doc: dict[str, Any],
    root: Path,
    observation: ObservationSpec,
    where: str,
    n_uavs: int | None,
    action_filter: GainMargin | None = None,
) -> RoutePrior | None:
    """The bundle's `route_prior` (absent or null: none), or a BundleError naming it."""
    data = doc.get("route_prior")
    if data is None:
        return None
    if n_uavs is None:
        raise BundleError(
            f"{where}: field route_prior: a fleet-agnostic bundle has no fixed fleet for a route"
        )
    if not observation.ends_with_move_gains:
        raise BundleError(
            f"{where}: field route_prior needs an encoding that ends with the move gains (ego "
            f"v3), not {observation.encoding!r} v{observation.version}"
        )
    try:
        prior = RoutePrior.from_json(data, root, doc.get("files"))
    except RoutePriorError as exc:
        raise BundleError(f"{where}: {exc}") from None
    if prior.n_uavs != n_uavs:
        raise BundleError(
            f"{where}: field route_prior: the route is for {prior.n_uavs} UAVs, the bundle "
            f"for {n_uavs}"
        )
    if prior.off_route_max_loss_pct is not None and action_filter is None:
        raise BundleError(
            f"{where}: field route_prior.off_route_max_loss_pct = "
            f"{prior.off_route_max_loss_pct:g} narrows the action filter, but the bundle has "
            "no field action_filter"
        )
    return prior


def gains_unread(network: Any, action_filter: GainMargin) -> bool:
    """Whether the network's input ends before the filter's move gains (so they may be left
    unscored)."""
    return isinstance(network, DeepSetSpec) and action_filter.gain_start >= network.read_dim


def load_bundle(
    path: str | Path,
    n_uavs: int | None = None,
    obs_dim: int | None = None,
    n_ues: int | None = None,
    area_m: tuple[float, float] | None = None,
) -> PolicyBundle:
    """Load and validate a bundle; optionally check it against the scenario in use (fleet size;
    for a fleet-agnostic bundle also the UE count and the area's (width, height) against its
    `trained_ranges`).

    Raises `BundleError` naming the file and field for anything corrupt, unknown or mismatched.
    """
    from uavctl.resources import ResourceError, resolve_policy

    try:
        root = resolve_policy(path)  # a folder as given, or a shipped bundle by name (`paper-dqn`)
    except ResourceError as exc:
        raise BundleError(str(exc)) from None
    pj = root / POLICY_JSON
    where = str(pj)
    if not root.is_dir():
        raise BundleError(f"{root}: no such policy bundle directory")
    try:
        doc = json.loads(pj.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BundleError(f"{where}: missing (not a policy bundle)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BundleError(f"{where}: corrupt JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise BundleError(f"{where}: must hold a JSON object")
    if doc.get("format") != BUNDLE_FORMAT:
        raise BundleError(
            f"{where}: field format = {doc.get('format')!r}, expected {BUNDLE_FORMAT!r}"
        )
    fv = _field(doc, "format_version", where, int)
    if fv != BUNDLE_FORMAT_VERSION:
        raise BundleError(
            f"{where}: field format_version = {fv} is not supported (this uavctl reads "
            f"{BUNDLE_FORMAT_VERSION})"
        )
    net = _field(doc, "network", where, dict)
    if net.get("kind") == DeepSetSpec.kind:
        return _load_deep_set(root, doc, net, where, n_uavs, obs_dim, n_ues, area_m)
    try:
        sizes = {k: net[k] for k in ("n_agents", "obs_dim", "n_actions")}
        hidden_sizes = list(net["hidden_sizes"])
        network = NetworkSpec(
            n_agents=sizes["n_agents"],
            obs_dim=sizes["obs_dim"],
            hidden_sizes=tuple(hidden_sizes),
            n_actions=sizes["n_actions"],
            activation=str(net["activation"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise BundleError(f"{where}: field network is malformed: {exc!r}") from None
    named = [*sizes.items(), *((f"hidden_sizes[{i}]", h) for i, h in enumerate(hidden_sizes))]
    for key, value in named:
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise BundleError(f"{where}: field network.{key} = {value!r} must be an integer ≥ 1")
    if network.activation not in ACTIVATIONS:
        raise BundleError(f"{where}: field network.activation = {network.activation!r} unknown")
    observation = _observation_field(doc, where)
    if observation.obs_dim != network.obs_dim:
        raise BundleError(
            f"{where}: field network.obs_dim = {network.obs_dim} does not match the observation "
            f"encoding's size {observation.obs_dim}"
        )
    if observation.n_uavs != network.n_agents or _field(doc, "n_uavs", where, int) != (
        network.n_agents
    ):
        raise BundleError(
            f"{where}: fields n_uavs / observation.n_uavs / network.n_agents disagree"
        )
    _check_moves_fields(doc, where, network.n_actions, observation, network.n_agents)
    tensors = _read_weights(root, doc, where)
    wmeta = doc["weights"]
    wfile = root / str(wmeta.get("file", WEIGHTS_FILE))
    n_blocks = _hidden_blocks_field(wmeta, network, where)
    weights = []
    for i, (n_in, n_out) in enumerate(network.layer_shapes()):
        hidden = 0 < i < len(network.layer_shapes()) - 1
        try:
            if n_blocks and hidden:
                w = _dense_from_blocks(
                    tensors[f"layers.{i}.weight_blocks"], network.n_agents, n_blocks, n_in, n_out,
                    f"{wfile}: tensor layers.{i}.weight_blocks",
                )  # fmt: skip
            else:
                w = tensors[f"layers.{i}.weight"]
            b = tensors[f"layers.{i}.bias"]
        except KeyError as exc:
            raise BundleError(f"{wfile}: missing tensor {exc.args[0]}") from None
        if w.shape != (network.n_agents, n_in, n_out) or b.shape != (network.n_agents, n_out):
            raise BundleError(
                f"{wfile}: tensor layers.{i} has shape {w.shape}/{b.shape}, policy.json field "
                f"network expects ({network.n_agents}, {n_in}, {n_out})/"
                f"({network.n_agents}, {n_out})"
            )
        weights.append((w.astype(np.float32), b.astype(np.float32)))
    action_filter = _action_filter_field(doc, observation, where, network)
    forecast = _ue_forecast_field(doc, observation, where)
    prior = _route_prior_field(doc, root, observation, where, network.n_agents, action_filter)
    bundle = PolicyBundle(root, network, observation, weights, doc, action_filter, forecast, prior)
    if n_uavs is not None:
        bundle.check_compatible(n_uavs, obs_dim)
    return bundle


def _load_deep_set(
    root: Path,
    doc: dict[str, Any],
    net: dict[str, Any],
    where: str,
    n_uavs: int | None,
    obs_dim: int | None,
    n_ues: int | None,
    area_m: tuple[float, float] | None,
) -> PolicyBundle:
    """The fleet-agnostic half of `load_bundle` (network kind `deep-set`)."""
    try:
        network = DeepSetSpec.from_json(net)
    except (KeyError, TypeError, ValueError) as exc:
        raise BundleError(f"{where}: field network is malformed: {exc!r}") from None
    if network.activation not in ACTIVATIONS:
        raise BundleError(f"{where}: field network.activation = {network.activation!r} unknown")
    observation = _observation_field(doc, where)
    if not observation.encoder.fleet_agnostic:
        raise BundleError(
            f"{where}: field observation.encoding = {observation.encoding!r} is bound to one "
            "fleet; a deep-set network needs a fleet-agnostic encoding (ego-set)"
        )
    if observation.obs_dim != network.obs_dim or net.get("obs_dim", network.obs_dim) != (
        network.obs_dim
    ):
        raise BundleError(
            f"{where}: field network.obs_dim = {net.get('obs_dim')} does not match the "
            f"observation encoding's size {observation.obs_dim}"
        )
    if (
        DeepSetSpec.for_observation(
            observation,
            uav_hidden=network.uav_hidden,
            gbs_hidden=network.gbs_hidden,
            head_hidden=network.head_hidden,
            n_actions=network.n_actions,
            activation=network.activation,
        )
        != network
    ):
        raise BundleError(
            f"{where}: field network (own_dim/slots/unread_dim) does not match the "
            "observation's layout"
        )
    _check_ranges_field(doc.get("trained_ranges"), where)
    _check_moves_fields(doc, where, network.n_actions, observation, None)
    tensors = _read_weights(root, doc, where)
    weights: dict[str, NDArray[np.float32]] = {}
    for name, shape in network.tensor_shapes().items():
        if name not in tensors:
            raise BundleError(f"{root / WEIGHTS_FILE}: missing tensor {name}")
        if tuple(tensors[name].shape) != shape:
            raise BundleError(
                f"{root / WEIGHTS_FILE}: tensor {name} has shape {tuple(tensors[name].shape)}, "
                f"policy.json field network expects {shape}"
            )
        weights[name] = tensors[name].astype(np.float32)
    action_filter = _action_filter_field(doc, observation, where, network)
    forecast = _ue_forecast_field(doc, observation, where)
    _route_prior_field(doc, root, observation, where, None)  # refused: no fixed fleet
    bundle = PolicyBundle(root, network, observation, weights, doc, action_filter, forecast)
    if n_uavs is not None:
        bundle.check_compatible(n_uavs, obs_dim, n_ues, area_m)
    return bundle


def _hidden_blocks_field(wmeta: dict[str, Any], network: NetworkSpec, where: str) -> int:
    """K of `weights.hidden_blocks` (0: the hidden layers are stored dense)."""
    k = wmeta.get("hidden_blocks")
    if k is None:
        return 0
    n_hidden = len(network.hidden_sizes)
    ok = isinstance(k, int) and not isinstance(k, bool) and k >= 2
    if not ok or n_hidden < 2 or any(h % k for h in network.hidden_sizes):
        raise BundleError(
            f"{where}: field weights.hidden_blocks = {k!r}: must be an integer ≥ 2 dividing "
            f"every hidden size {list(network.hidden_sizes)} (a network with ≥ 2 hidden layers)"
        )
    return k


def _dense_from_blocks(
    blocks: NDArray[np.float32], n_agents: int, k: int, n_in: int, n_out: int, what: str
) -> NDArray[np.float32]:
    """(A, K, in/K, out/K) diagonal blocks → the dense (A, in, out) layer, zeros elsewhere."""
    h_in, h_out = n_in // k, n_out // k
    if blocks.shape != (n_agents, k, h_in, h_out):
        raise BundleError(
            f"{what} has shape {blocks.shape}, policy.json fields network and "
            f"weights.hidden_blocks expect ({n_agents}, {k}, {h_in}, {h_out})"
        )
    dense = np.zeros((n_agents, n_in, n_out), dtype=np.float32)
    for m in range(k):
        dense[:, m * h_in : (m + 1) * h_in, m * h_out : (m + 1) * h_out] = blocks[:, m]
    return dense


def _read_weights(root: Path, doc: dict[str, Any], where: str) -> dict[str, Any]:
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    wmeta = _field(doc, "weights", where, dict)
    wfile = root / str(wmeta.get("file", WEIGHTS_FILE))
    if not wfile.is_file():
        raise BundleError(f"{wfile}: missing weights file")
    digest = wmeta.get("sha256")
    if not isinstance(digest, str):
        raise BundleError(
            f"{where}: field weights.sha256 = {digest!r}: missing; every bundle names its "
            "weights' SHA-256 (uavctl export writes it), so corrupt weights are refused"
        )
    if _sha256(wfile) != digest:
        raise BundleError(
            f"{wfile}: corrupt (SHA-256 differs from policy.json field weights.sha256)"
        )
    try:
        tensors = dict(load_file(str(wfile)))
    except (SafetensorError, OSError, ValueError) as exc:
        raise BundleError(f"{wfile}: corrupt safetensors file: {exc}") from None
    for name, tensor in tensors.items():
        if not np.issubdtype(tensor.dtype, np.floating):
            raise BundleError(f"{wfile}: tensor {name} has dtype {tensor.dtype}, not a float")
        if not np.all(np.isfinite(tensor)):
            raise BundleError(f"{wfile}: tensor {name} holds NaN or infinite values")
    return tensors


def _check_moves_fields(
    doc: dict[str, Any],
    where: str,
    n_actions: int,
    observation: ObservationSpec,
    n_uavs: int | None,
) -> None:
    """`actions` (the paper's five moves, as `action_table()`), `step_m` (finite, > 0) and, where
    present, `initial_uav_xy_m` (n_uavs finite points in the observation's area)."""
    actions = _field(doc, "actions", where, list)
    if len(actions) != n_actions:
        raise BundleError(
            f"{where}: field actions lists {len(actions)} moves, network has {n_actions}"
        )
    expected = action_table()
    for i, (got, want) in enumerate(zip(actions, expected, strict=True)):
        same = isinstance(got, dict) and all(
            k in got and got[k] == v for k, v in want.items() if k != "name"
        )
        if not same:
            raise BundleError(
                f"{where}: field actions[{i}] = {got!r}, expected {want!r} (the moves of "
                "uavctl.policy.action_table(), in that order)"
            )
    step_m = _field(doc, "step_m", where, (int, float))
    if not (math.isfinite(step_m) and step_m > 0):
        raise BundleError(f"{where}: field step_m = {step_m!r} must be a finite length > 0 m")
    init = doc.get("initial_uav_xy_m")
    if init is None:
        return
    try:
        xy = np.asarray(init, dtype=np.float64)
    except (TypeError, ValueError):
        xy = np.empty(0)
    width, height = observation.width_m, observation.height_m
    ok = (
        xy.ndim == 2 and xy.shape[1] == 2 and (n_uavs is None or len(xy) == n_uavs)
        and bool(np.all(np.isfinite(xy)))
        and bool(np.all((xy >= 0) & (xy <= np.array([width, height]))))
    )  # fmt: skip
    if not ok:
        raise BundleError(
            f"{where}: field initial_uav_xy_m = {init!r} must list "
            f"{n_uavs if n_uavs is not None else 'the'} (x, y) points inside the "
            f"{width:g} × {height:g} m area"
        )


__all__ = [
    "BUNDLE_FORMAT",
    "BlockMLP",
    "BundleError",
    "DeepSetSpec",
    "NetworkSpec",
    "PolicyBundle",
    "action_table",
    "load_bundle",
    "mlp_forward",
    "save_bundle",
]
