"""The fleet-agnostic Q-network: one deep set shared by every UAV (`ego-set` observations).

    q(o) = head([own, pool(φ_uav(slot) for UAV slots), pool(φ_gbs(slot) for GBS slots)])

`own` is the UAV's own part of the observation (densities, edges, phase); each slot is
(dx, dy, distance, valid) of one neighbour UAV or ground station; φ is a small MLP applied to
every slot alike and `pool` is the masked mean and masked max over the valid slots plus the share
of valid slots. Pooling makes Q invariant to the order of the neighbours and lets the fleet have
any size: K slots hold the K nearest, fewer are masked. All UAVs share the weights, so a whole
fleet is one batched forward pass: `q_values((M, obs_dim)) -> (M, 5)`.

Two forms of the same arithmetic, with the same tensors (`weights.safetensors` of a bundle):
`DeepSetSpec.forward_numpy` (runtime, numpy only: the controller needs no torch) and
`torch_module(spec)` (training, and the batched torch path that runs on CUDA when present).
Tensor names: `{part}.{i}.weight` (in, out) and `{part}.{i}.bias` (out,), part ∈ phi_uav,
phi_gbs, head.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from uavctl.policy.observation import SLOT_FEATURES

if TYPE_CHECKING:
    from uavctl.policy.action_filter import GainMargin

F32 = NDArray[np.float32]
PARTS = ("phi_uav", "phi_gbs", "head")
SLOT_INPUTS = SLOT_FEATURES - 1  # (dx, dy, distance); the last value is the valid mask


@dataclass(frozen=True)
class DeepSetSpec:
    """Constructor arguments of the shared deep-set Q-network (stored in policy.json)."""

    own_dim: int
    n_uav_slots: int
    n_gbs_slots: int
    uav_hidden: tuple[int, ...] = (64, 64)
    gbs_hidden: tuple[int, ...] = (32,)
    head_hidden: tuple[int, ...] = (128, 128)
    n_actions: int = 5
    activation: str = "relu"
    # trailing observation values the network does not read: `ego-set` v2's move gains, which
    # only the bundle's action filter reads (a v1 network guarded by `uavctl bundle guard`)
    unread_dim: int = 0

    kind = "deep-set"

    @property
    def obs_dim(self) -> int:
        return self.read_dim + self.unread_dim

    @property
    def read_dim(self) -> int:
        """The observation values the network reads: own part, then the slots."""
        return self.own_dim + SLOT_FEATURES * (self.n_uav_slots + self.n_gbs_slots)

    @property
    def head_in(self) -> int:
        return self.own_dim + 2 * self.uav_hidden[-1] + 1 + 2 * self.gbs_hidden[-1] + 1

    def part_sizes(self) -> dict[str, list[int]]:
        return {
            "phi_uav": [SLOT_INPUTS, *self.uav_hidden],
            "phi_gbs": [SLOT_INPUTS, *self.gbs_hidden],
            "head": [self.head_in, *self.head_hidden, self.n_actions],
        }

    def tensor_shapes(self) -> dict[str, tuple[int, ...]]:
        """Every tensor of the network by its bundle name → shape."""
        out: dict[str, tuple[int, ...]] = {}
        for part, sizes in self.part_sizes().items():
            for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
                out[f"{part}.{i}.weight"] = (n_in, n_out)
                out[f"{part}.{i}.bias"] = (n_out,)
        return out

    def to_json(self) -> dict[str, Any]:
        # `unread_dim` only where set, so bundles written before it read back unchanged
        unread = {"unread_dim": self.unread_dim} if self.unread_dim else {}
        return {
            "kind": self.kind,
            "own_dim": self.own_dim,
            "n_uav_slots": self.n_uav_slots,
            "n_gbs_slots": self.n_gbs_slots,
            "uav_hidden": list(self.uav_hidden),
            "gbs_hidden": list(self.gbs_hidden),
            "head_hidden": list(self.head_hidden),
            "n_actions": self.n_actions,
            "activation": self.activation,
            "obs_dim": self.obs_dim,
            **unread,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> DeepSetSpec:
        return cls(
            own_dim=int(data["own_dim"]),
            n_uav_slots=int(data["n_uav_slots"]),
            n_gbs_slots=int(data["n_gbs_slots"]),
            uav_hidden=tuple(int(h) for h in data["uav_hidden"]),
            gbs_hidden=tuple(int(h) for h in data["gbs_hidden"]),
            head_hidden=tuple(int(h) for h in data["head_hidden"]),
            n_actions=int(data["n_actions"]),
            activation=str(data["activation"]),
            unread_dim=int(data.get("unread_dim", 0)),
        )

    @classmethod
    def for_observation(cls, observation: Any, **sizes: Any) -> DeepSetSpec:
        """The network for an `ego-set` ObservationSpec (its slot counts and own size)."""
        from uavctl.policy.observation import ego_set_layout

        own, n_uav, n_gbs = ego_set_layout(observation.params)
        read = own + SLOT_FEATURES * (n_uav + n_gbs)
        sizes.setdefault("unread_dim", observation.obs_dim - read)
        return cls(own, n_uav, n_gbs, **sizes)

    # --- numpy forward (runtime) ---------------------------------------------------------------
    def forward_numpy(self, weights: dict[str, F32], obs: F32) -> F32:
        """(B, obs_dim) observations → (B, n_actions) Q-values, on one BLAS thread: for matrices
        this small, BLAS threads only wait on each other (100× slower on a loaded machine)."""
        with _one_blas_thread():
            return self._forward_numpy(weights, obs)

    def _forward_numpy(self, weights: dict[str, F32], obs: F32) -> F32:
        act = _relu if self.activation == "relu" else np.tanh
        own, uav, gbs = self.split(np.asarray(obs, dtype=np.float32))
        feats = [own]
        for part, slots in (("phi_uav", uav), ("phi_gbs", gbs)):
            mask = slots[..., -1:]
            h = slots[..., :SLOT_INPUTS]
            for i in range(len(self.part_sizes()[part]) - 1):
                h = act(h @ weights[f"{part}.{i}.weight"] + weights[f"{part}.{i}.bias"])
            feats += _pool_numpy(h, mask)
        h = np.concatenate(feats, axis=-1)
        last = len(self.part_sizes()["head"]) - 2
        for i in range(last + 1):
            h = h @ weights[f"head.{i}.weight"] + weights[f"head.{i}.bias"]
            if i < last:
                h = act(h)
        return h.astype(np.float32)

    def split(self, obs: Any) -> tuple[Any, Any, Any]:
        """(…, obs_dim) → own (…, own_dim), UAV slots (…, K, 4), GBS slots (…, G, 4)."""
        a = self.own_dim
        b = a + SLOT_FEATURES * self.n_uav_slots
        lead = obs.shape[:-1]
        return (
            obs[..., :a],
            obs[..., a:b].reshape(*lead, self.n_uav_slots, SLOT_FEATURES),
            obs[..., b : self.read_dim].reshape(*lead, self.n_gbs_slots, SLOT_FEATURES),
        )


_BLAS: list[Any] = []  # the threadpoolctl controller, made on first use


def _one_blas_thread() -> Any:
    if not _BLAS:
        from threadpoolctl import ThreadpoolController

        _BLAS.append(ThreadpoolController())
    return _BLAS[0].limit(limits=1, user_api="blas")


def _relu(x: F32) -> F32:
    return np.maximum(x, 0.0)


def _pool_numpy(h: F32, mask: F32) -> list[F32]:
    """Masked mean, masked max (0 when no slot is valid) and the share of valid slots, over the
    slot axis."""
    n_valid = mask.sum(axis=-2)  # (B, 1)
    mean = (h * mask).sum(axis=-2) / np.maximum(n_valid, 1.0)
    masked = np.where(mask > 0, h, -np.inf)
    mx = masked.max(axis=-2) if h.shape[-2] else np.zeros_like(mean)
    mx = np.where(n_valid > 0, mx, 0.0).astype(np.float32)
    share = n_valid / max(h.shape[-2], 1)
    return [mean.astype(np.float32), mx, share.astype(np.float32)]


def init_weights(spec: DeepSetSpec, seed: int) -> dict[str, F32]:
    """nn.Linear's default init range (U(±1/√in)), from a numpy generator (tests, examples)."""
    rng = np.random.default_rng(seed)
    out = {}
    for name, shape in spec.tensor_shapes().items():
        bound = 1.0 / np.sqrt(shape[0] if name.endswith("weight") else _fan_in(spec, name))
        out[name] = rng.uniform(-bound, bound, shape).astype(np.float32)
    return out


def _fan_in(spec: DeepSetSpec, bias_name: str) -> int:
    return spec.tensor_shapes()[bias_name.replace(".bias", ".weight")][0]


# --- torch -----------------------------------------------------------------------------------


def torch_module(spec: DeepSetSpec, weights: dict[str, F32] | None = None) -> Any:
    """The network as a `torch.nn.Module`: forward (…, obs_dim) → (…, n_actions); `weights`
    (bundle tensors) loaded when given. torch is imported here only (not needed at run time)."""
    import torch
    from torch import nn

    class DeepSetQNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.spec = spec
            self.parts = nn.ModuleDict(
                {
                    part: nn.ModuleList(
                        nn.Linear(n_in, n_out) for n_in, n_out in itertools.pairwise(sizes)
                    )
                    for part, sizes in spec.part_sizes().items()
                }
            )

        def _layers(self, part: str) -> Any:
            return self.parts[part]  # an nn.ModuleList (typed as a plain Module by torch)

        def _act(self, x: Any) -> Any:
            return torch.relu(x) if spec.activation == "relu" else torch.tanh(x)

        def forward(self, obs: Any) -> Any:
            own, uav, gbs = spec.split(obs)
            feats = [own]
            for part, slots in (("phi_uav", uav), ("phi_gbs", gbs)):
                mask = slots[..., -1:]
                h = slots[..., :SLOT_INPUTS]
                for layer in self._layers(part):
                    h = self._act(layer(h))
                n_valid = mask.sum(dim=-2)
                mean = (h * mask).sum(dim=-2) / n_valid.clamp(min=1.0)
                masked = torch.where(mask > 0, h, torch.full_like(h, -torch.inf))
                mx = torch.where(n_valid > 0, masked.amax(dim=-2), torch.zeros_like(mean))
                feats += [mean, mx, n_valid / max(slots.shape[-2], 1)]
            h = torch.cat(feats, dim=-1)
            head = self._layers("head")
            for i, layer in enumerate(head):
                h = layer(h)
                if i < len(head) - 1:
                    h = self._act(h)
            return h

        def numpy_weights(self) -> dict[str, F32]:
            """The bundle tensors: Linear weight transposed to (in, out)."""
            out = {}
            for part in PARTS:
                for i, layer in enumerate(self._layers(part)):
                    w = layer.weight.detach().cpu().numpy().T
                    out[f"{part}.{i}.weight"] = np.ascontiguousarray(w, dtype=np.float32)
                    out[f"{part}.{i}.bias"] = layer.bias.detach().cpu().numpy().astype(np.float32)
            return out

        def load_numpy_weights(self, tensors: dict[str, F32]) -> None:
            with torch.no_grad():
                for part in PARTS:
                    for i, layer in enumerate(self._layers(part)):
                        w = torch.as_tensor(np.asarray(tensors[f"{part}.{i}.weight"]).T.copy())
                        layer.weight.copy_(w)
                        layer.bias.copy_(torch.as_tensor(tensors[f"{part}.{i}.bias"]))

    module = DeepSetQNet()
    if weights is not None:
        module.load_numpy_weights(weights)
    return module


class TorchFleetPolicy:
    """A fleet-agnostic bundle's network on a torch device (`auto`: CUDA when present): the
    whole fleet's Q-values in one forward pass. Same numbers as the numpy path (float32), and
    the same moves: greedy within the bundle's action filter when it has one."""

    def __init__(
        self,
        spec: DeepSetSpec,
        weights: dict[str, F32],
        device: str = "auto",
        cpu_threads: int | None = 1,
        action_filter: GainMargin | None = None,
    ) -> None:
        """`cpu_threads`: on the CPU, torch's (process-wide) intra-op threads; one is fastest for
        a net this small (more only wait on each other, badly so on a loaded machine); None
        leaves torch's setting alone."""
        import torch

        self.action_filter = action_filter

        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        if self.device.type == "cpu" and cpu_threads is not None:
            torch.set_num_threads(cpu_threads)
        self.module = torch_module(spec, weights).to(self.device).eval()

    def q_values(self, observations: F32) -> F32:
        import torch

        with torch.inference_mode():
            x = torch.as_tensor(np.asarray(observations, np.float32), device=self.device)
            return self.module(x).cpu().numpy()

    def act(self, observations: F32) -> NDArray[np.int64]:
        q = self.q_values(observations)
        if self.action_filter is not None:
            return self.action_filter.choose(q, np.asarray(observations, np.float32))
        return np.argmax(q, axis=-1).astype(np.int64)
