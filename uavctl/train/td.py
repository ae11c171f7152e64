"""The one TD learner: replay memory, n-step returns, the DQN loss, the target net.

Offline training (`uavctl.train.dqn`), flight-in-the-loop learning (`uavctl.train.online`) and
`uavctl train --from-runs` all learn through `TDLearner`, configured by the same `Args` (a
bundle's `training` record for the last two), so a setting such as `n_step`, `double_dqn` or
`loss` means the same in all three.

- `ReplayMemory`: one circular memory per agent (torch tensors (A, N, …)); agents may hold
  different counts (an agent whose link was down contributes nothing that instant).
- `NStepWindow`: turns a stream of consecutive 1-step transitions into n-step ones,
  (s_t, a_t, Σ_{i<n} γ^i r_{t+i}, s_{t+n}); a gap in the stream (non-consecutive instants)
  restarts the window, so a return never spans instants that were not flown in a row.
- `TDLearner.update()`: one gradient step of every ready agent's DQN, target
  r + γ^n · Q_target(s', a*) with a* = argmax Q_target (or argmax Q_online: double DQN), MSE or
  Huber, gradient norm clipped, target net copied every C steps. Episodes end by a time limit
  only, so the target always bootstraps.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from uavctl.policy.bundle import PolicyBundle
    from uavctl.train.dqn import Args


def masked_argmax(q: Any, obs: Any, gain_margin: tuple[int, float] | None) -> Any:
    """argmax over the last axis of Q (…, n_actions), among the moves the `gain-margin` filter
    allows when `gain_margin` = (start of the five move gains in obs, margin) is given: the same
    rule as `uavctl.policy.action_filter.GainMargin.allowed`, in torch."""
    if gain_margin is None:
        return q.argmax(-1)
    start, margin = gain_margin
    gain = obs[..., start : start + q.shape[-1]].float()
    allowed = gain >= gain.max(-1, keepdim=True).values - float(margin)
    return q.masked_fill(~allowed, float("-inf")).argmax(-1)


def _torch() -> Any:
    import torch

    return torch


class ReplayMemory:
    """Per-agent circular replay memory of (s, a, n-step return, s_{t+n}), torch (A, N, …)."""

    def __init__(self, n_agents: int, capacity: int, obs_dim: int, device: Any = "cpu") -> None:
        torch = _torch()
        self.n_agents = n_agents
        self.capacity = int(capacity)
        self.obs = torch.zeros((n_agents, capacity, obs_dim), device=device)
        self.next_obs = torch.zeros((n_agents, capacity, obs_dim), device=device)
        self.actions = torch.zeros((n_agents, capacity), dtype=torch.int64, device=device)
        self.rewards = torch.zeros((n_agents, capacity), device=device)  # n-step returns
        self.pos = np.zeros(n_agents, np.int64)
        self.size = np.zeros(n_agents, np.int64)

    def add(self, obs: Any, actions: Any, returns: Any, next_obs: Any) -> None:
        """K transitions for every agent: obs (A, K, D), actions (A, K), returns (A, K)."""
        torch = _torch()
        dev = self.obs.device
        k = obs.shape[1]
        if np.all(self.pos == self.pos[0]):  # the batched path: all agents in step
            idx = torch.as_tensor((int(self.pos[0]) + np.arange(k)) % self.capacity, device=dev)
            self.obs[:, idx] = torch.as_tensor(obs, dtype=torch.float32, device=dev)
            self.next_obs[:, idx] = torch.as_tensor(next_obs, dtype=torch.float32, device=dev)
            self.actions[:, idx] = torch.as_tensor(actions, dtype=torch.int64, device=dev)
            self.rewards[:, idx] = torch.as_tensor(returns, dtype=torch.float32, device=dev)
            self.pos[:] = (self.pos + k) % self.capacity
            self.size[:] = np.minimum(self.size + k, self.capacity)
            return
        for j in range(self.n_agents):
            for i in range(k):
                self.add_one(j, obs[j, i], actions[j, i], returns[j, i], next_obs[j, i])

    def add_one(self, agent: int, obs: Any, action: int, ret: float, next_obs: Any) -> None:
        """One transition of one agent."""
        torch = _torch()
        dev = self.obs.device
        i = int(self.pos[agent])
        self.obs[agent, i] = torch.as_tensor(obs, dtype=torch.float32, device=dev)
        self.next_obs[agent, i] = torch.as_tensor(next_obs, dtype=torch.float32, device=dev)
        self.actions[agent, i] = int(action)
        self.rewards[agent, i] = float(ret)
        self.pos[agent] = (i + 1) % self.capacity
        self.size[agent] = min(int(self.size[agent]) + 1, self.capacity)

    def sample(self, batch_size: int, generator: Any) -> tuple[Any, Any, Any, Any]:
        """Uniform with replacement, independently per agent → (A, B, …) tensors.

        An agent with an empty memory samples slot 0 (the learner masks it out)."""
        torch = _torch()
        shape = (self.n_agents, batch_size)
        if np.all(self.size == self.size[0]):
            idx = torch.randint(0, max(int(self.size[0]), 1), shape, generator=generator)
        else:
            sizes = torch.as_tensor(np.maximum(self.size, 1), dtype=torch.float64)[:, None]
            idx = (torch.rand(shape, generator=generator, dtype=torch.float64) * sizes).long()
        idx = idx.to(self.obs.device)
        rows = torch.arange(self.n_agents, device=self.obs.device)[:, None]
        return (
            self.obs[rows, idx],
            self.actions[rows, idx],
            self.rewards[rows, idx],
            self.next_obs[rows, idx],
        )

    def state_dict(self) -> dict[str, Any]:
        torch = _torch()
        return {
            "obs": self.obs.cpu(),
            "next_obs": self.next_obs.cpu(),
            "actions": self.actions.cpu(),
            "rewards": self.rewards.cpu(),
            "pos": torch.as_tensor(self.pos),
            "size": torch.as_tensor(self.size),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        dev = self.obs.device
        self.obs = state["obs"].to(dev)
        self.next_obs = state["next_obs"].to(dev)
        self.actions = state["actions"].to(dev)
        self.rewards = state["rewards"].to(dev)
        # checkpoints before the one learner held one int for all agents
        self.pos = np.broadcast_to(np.asarray(state["pos"], np.int64), (self.n_agents,)).copy()
        self.size = np.broadcast_to(np.asarray(state["size"], np.int64), (self.n_agents,)).copy()


class NStepWindow:
    """n-step returns from consecutive 1-step transitions (arrays of any shape, numpy or torch).

    `push` returns the n-step transition of the oldest step once n steps are in the window
    (n = 1: the transition itself), else None; the last n − 1 steps of a stream have no full
    window and are never returned. `key` (e.g. the instant) restarts the window when the stream
    is not consecutive (key ≠ previous key + 1)."""

    def __init__(self, n_step: int, gamma: float) -> None:
        if n_step < 1:
            raise ValueError(f"n_step must be ≥ 1, got {n_step}")
        self.n_step = int(n_step)
        self.gamma = float(gamma)
        self._window: list[tuple[Any, Any, Any]] = []
        self._last_key: int | None = None

    def reset(self) -> None:
        self._window.clear()
        self._last_key = None

    def push(
        self, obs: Any, action: Any, reward: Any, next_obs: Any, key: int | None = None
    ) -> tuple[Any, Any, Any, Any] | None:
        if key is not None:
            if self._last_key is not None and key != self._last_key + 1:
                self._window.clear()
            self._last_key = key
        self._window.append((obs, action, reward))
        if len(self._window) < self.n_step:
            return None
        ret = sum(self.gamma**i * w[2] for i, w in enumerate(self._window))
        first_obs, first_action, _ = self._window.pop(0)
        return first_obs, first_action, ret, next_obs


class TDLearner:
    """The per-agent DQNs (online + target), Adam, the replay memory and the TD update."""

    def __init__(
        self,
        args: Args,
        n_agents: int,
        obs_dim: int,
        n_actions: int = 5,
        device: Any = "cpu",
        capacity: int | None = None,
        make_net: Any = None,
    ) -> None:
        """`make_net()`: builds the Q-network (forward (A, B, obs_dim) → (A, B, n_actions));
        default: one MLP per agent (`make_agent_mlps`). The fleet-agnostic trainer passes the
        shared deep set with A = 1 (every UAV's transitions in one memory)."""
        torch = _torch()
        from uavctl.train.dqn import make_agent_mlps

        self.args = args
        self.device = torch.device(device) if isinstance(device, str) else device
        self.n_agents = n_agents
        if make_net is None:

            def make_net() -> Any:
                return make_agent_mlps(
                    n_agents,
                    obs_dim,
                    args.hidden_sizes,
                    n_actions,
                    args.activation,
                    shared=args.share_weights,
                )

        self.q_net = make_net().to(self.device)
        self.target_net = make_net().to(self.device)
        self.target_net.load_state_dict(self.q_net.state_dict())
        self.optimizer = torch.optim.Adam(self.q_net.parameters(), lr=args.learning_rate)
        self.memory = ReplayMemory(n_agents, capacity or args.buffer_size, obs_dim, self.device)
        self.generator = torch.Generator().manual_seed(args.seed + 7)
        self.update_step = 0
        # (gain start, margin): greedy moves and the TD target's max within the `gain-margin`
        # filter (`Args.max_loss_pct`); None: over all moves
        self.gain_margin: tuple[int, float] | None = None
        self.last_loss = float("nan")  # mean TD loss per ready agent of the last update
        # demonstrations (DQfD): a fixed memory, TD + large-margin loss on its samples
        self.demo_memory: ReplayMemory | None = None
        self.last_margin_loss = float("nan")
        self.last_demo_agreement = float("nan")  # share of demo samples where argmax Q = a_E
        # fine-tuning anchor: a frozen copy of the starting weights (`anchor_weight` > 0)
        self.anchor_net: Any = None
        self.last_anchor_loss = float("nan")

    def freeze_anchor(self) -> None:
        """The current weights become the anchor that `anchor_weight` pulls toward (a no-op
        with `anchor_weight` 0)."""
        weight = float(self.args.anchor_weight)
        if not weight >= 0.0:
            raise ValueError(f"anchor_weight must be ≥ 0, got {weight}")
        if weight == 0.0:
            self.anchor_net = None
            return
        import copy

        self.anchor_net = copy.deepcopy(self.q_net).eval()
        for param in self.anchor_net.parameters():
            param.requires_grad_(False)

    def set_demonstrations(self, obs: Any, actions: Any, returns: Any, next_obs: Any) -> None:
        """Fixed demonstration transitions, per agent: obs (A, K, D), actions/returns (A, K)."""
        k = int(obs.shape[1])
        self.demo_memory = ReplayMemory(self.n_agents, k, int(obs.shape[2]), self.device)
        self.demo_memory.add(obs, actions, returns, next_obs)

    @classmethod
    def from_bundle(
        cls, bundle: PolicyBundle, args: Args, device: Any = "cpu", capacity: int | None = None
    ) -> TDLearner:
        """A learner starting from a bundle's weights (online and from-runs fine-tuning)."""
        from uavctl.policy.bundle import BundleError, NetworkSpec

        net = bundle.network
        if not isinstance(net, NetworkSpec):
            raise BundleError(
                f"{bundle.path}: a fleet-agnostic (deep-set) bundle cannot be fine-tuned here yet "
                "(online / from-runs learning is for per-agent MLP bundles)"
            )
        if tuple(args.hidden_sizes) != tuple(net.hidden_sizes) or args.activation != net.activation:
            # the bundle's network wins: its weights define the architecture
            import dataclasses

            args = dataclasses.replace(
                args, hidden_sizes=tuple(net.hidden_sizes), activation=net.activation
            )
        learner = cls(args, net.n_agents, net.obs_dim, net.n_actions, device, capacity)
        learner.q_net.load_agent_weights(bundle.weights)
        learner.target_net.load_state_dict(learner.q_net.state_dict())
        learner.freeze_anchor()
        guard = bundle.action_filter  # the bundle acts within it: so do the learner's targets
        if guard is not None:
            learner.gain_margin = (guard.gain_start, guard.margin)
        return learner

    def load_bundle_weights(self, path: str, observation: Any) -> None:
        """Online and target nets from a bundle's weights (fine-tuning); the bundle's encoding
        and network must be this learner's, else a ValueError names what differs."""
        from uavctl.policy.bundle import NetworkSpec, load_bundle

        bundle = load_bundle(path, n_uavs=self.n_agents)
        extra_inputs = observation_extension(bundle.observation, observation)
        if extra_inputs is None:
            theirs, ours = bundle.observation.to_json(), observation.to_json()
            raise ValueError(f"init_bundle {path}: observation {theirs} is not the run's {ours}")
        net = bundle.network
        if not isinstance(net, NetworkSpec):
            raise ValueError(f"init_bundle {path}: a deep-set bundle, not a per-agent MLP")
        mine = (tuple(self.args.hidden_sizes), self.args.activation)
        if (tuple(net.hidden_sizes), net.activation) != mine:
            raise ValueError(
                f"init_bundle {path}: network hidden_sizes={tuple(net.hidden_sizes)}, "
                f"activation={net.activation!r}; the run has hidden_sizes={mine[0]}, "
                f"activation={mine[1]!r}"
            )
        weights = list(bundle.weights)
        if extra_inputs:  # the inputs the bundle did not see start with no effect
            w0, b0 = weights[0]
            pad = np.zeros((w0.shape[0], extra_inputs, w0.shape[2]), dtype=w0.dtype)
            weights[0] = (np.concatenate([w0, pad], axis=1), b0)
        try:
            self.q_net.load_agent_weights(weights)
        except ValueError as exc:
            raise ValueError(f"init_bundle {path}: {exc}") from None
        self.target_net.load_state_dict(self.q_net.state_dict())
        self.freeze_anchor()

    def ready(self) -> np.ndarray:
        """(A,) bool: agents whose memory holds `learning_starts` transitions (at least one)."""
        return self.memory.size >= max(1, int(self.args.learning_starts))

    def greedy(self, obs: Any) -> Any:
        """obs (A, B, D) → greedy actions (A, B) (torch, no gradient)."""
        torch = _torch()
        with torch.no_grad():
            return masked_argmax(self.q_net(obs), obs, self.gain_margin)

    def _batch(self, demo_only: bool) -> tuple[Any, Any, Any, Any, int]:
        """A mini-batch (A, B, …); its first `n_demo` samples come from the demonstrations."""
        torch = _torch()
        b = int(self.args.batch_size)
        demo = self.demo_memory
        share = 1.0 if demo_only else float(getattr(self.args, "demo_batch_share", 0.0))
        n_demo = 0 if demo is None else min(b, round(b * share))
        if n_demo == 0:
            return (*self.memory.sample(b, self.generator), 0)
        assert demo is not None
        from_demo = demo.sample(n_demo, self.generator)
        if n_demo == b:
            return (*from_demo, n_demo)
        from_replay = self.memory.sample(b - n_demo, self.generator)
        pairs = zip(from_demo, from_replay, strict=True)
        s, a, r, s2 = (torch.cat([x, y], dim=1) for x, y in pairs)
        return s, a, r, s2, n_demo

    def update(self, demo_only: bool = False) -> bool:
        """One gradient step for every ready agent (the others get no gradient); False if none.

        With demonstrations, part of the batch (`demo_batch_share`; all of it when `demo_only`)
        comes from them and adds the DQfD margin loss
        λ·(max_a [Q(s,a) + ℓ·(a ≠ a_E)] − Q(s,a_E)). With an anchor (`anchor_weight` β > 0)
        every sample adds β·mean_a (Q(s,a) − Q_anchor(s,a))²."""
        torch = _torch()
        args = self.args
        if demo_only:
            if self.demo_memory is None:
                raise RuntimeError("update(demo_only=True) without demonstrations")
            mask_np = np.ones(self.n_agents, bool)
        else:
            mask_np = self.ready()
        if not mask_np.any():
            return False
        s, a, r, s2, n_demo = self._batch(demo_only)
        with torch.no_grad():
            q_next_target = self.target_net(s2)
            if args.double_dqn:
                a2 = masked_argmax(self.q_net(s2), s2, self.gain_margin).unsqueeze(-1)
                q_next = q_next_target.gather(-1, a2).squeeze(-1)
            else:
                a2 = masked_argmax(q_next_target, s2, self.gain_margin).unsqueeze(-1)
                q_next = q_next_target.gather(-1, a2).squeeze(-1)
            # episodes end by a time limit only: always bootstrap
            td_target = r + args.gamma**args.n_step * q_next
        q_all = self.q_net(s)
        q_sa = q_all.gather(-1, a.unsqueeze(-1)).squeeze(-1)
        if args.loss == "huber":
            per = torch.nn.functional.smooth_l1_loss(q_sa, td_target, reduction="none")
        else:
            per = (q_sa - td_target) ** 2
        # mean per agent, summed over agents: the agents' nets train independently
        per_agent = per.mean(dim=1)
        if n_demo:
            q_demo, a_demo = q_all[:, :n_demo], a[:, :n_demo]
            margins = torch.full_like(q_demo, float(args.demo_margin))
            margins.scatter_(-1, a_demo.unsqueeze(-1), 0.0)
            margin = (q_demo + margins).max(-1).values - q_sa[:, :n_demo]
            per_agent = per_agent + float(args.demo_margin_weight) * margin.mean(dim=1)
            self.last_margin_loss = float(margin.mean().detach())
            agree = (q_demo.argmax(-1) == a_demo).float().mean()
            self.last_demo_agreement = float(agree.detach())
        if self.anchor_net is not None:
            with torch.no_grad():
                q_anchor = self.anchor_net(s)
            anchor = ((q_all - q_anchor) ** 2).mean(dim=(1, 2))
            per_agent = per_agent + float(args.anchor_weight) * anchor
            self.last_anchor_loss = float(anchor.mean().detach())
        if not mask_np.all():
            per_agent = per_agent * torch.as_tensor(mask_np, dtype=per.dtype, device=per.device)
        loss = per_agent.sum()
        self.optimizer.zero_grad()
        loss.backward()
        if args.max_grad_norm > 0:
            torch.nn.utils.clip_grad_norm_(self.q_net.parameters(), args.max_grad_norm)
        self.optimizer.step()
        self.update_step += 1
        self.last_loss = float(loss.detach()) / int(mask_np.sum())
        if self.update_step % args.target_update_steps == 0:
            self.target_net.load_state_dict(self.q_net.state_dict())
        return True

    def numpy_weights(self) -> list[tuple[np.ndarray, np.ndarray]]:
        return self.q_net.numpy_weights()  # type: ignore[no-any-return]

    def state_dict(self) -> dict[str, Any]:
        return {
            "q_net": self.q_net.state_dict(),
            "target_net": self.target_net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "replay": self.memory.state_dict(),
            "torch_generator": self.generator.get_state(),
            "update_step": self.update_step,
            **({} if self.anchor_net is None else {"anchor_net": self.anchor_net.state_dict()}),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.q_net.load_state_dict(state["q_net"])
        self.target_net.load_state_dict(state["target_net"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.anchor_net is not None and "anchor_net" in state:
            self.anchor_net.load_state_dict(state["anchor_net"])
        self.memory.load_state_dict(state["replay"])
        self.generator.set_state(state["torch_generator"])
        self.update_step = int(state["update_step"])


def observation_extension(parent: Any, run: Any) -> int | None:
    """How many inputs the run's observation appends to the parent bundle's (0: the same), or
    None when it is not an extension: an encoding whose components start with all of the
    parent's, with the same sizes and the same normalisation (e.g. `ego` v3 over `ego` v2 with
    equal parameters). Fine-tuning then starts with zero weights on the new inputs, so the
    starting policy is the parent's exactly."""
    import dataclasses

    if parent.to_json() == run.to_json():
        return 0
    same_frame = (
        all(
            getattr(parent, f) == getattr(run, f)
            for f in ("encoding", "n_uavs", "width_m", "height_m")
        )
        and parent.instants == run.instants
    )
    theirs, ours = parent.components, run.components
    prefix = [(c.name, c.size) for c in ours[: len(theirs)]] == [(c.name, c.size) for c in theirs]
    shared = dataclasses.asdict(parent.params)
    mine = dataclasses.asdict(run.params)
    params_agree = all(mine.get(k) == v for k, v in shared.items())
    if not (same_frame and prefix and params_agree and len(ours) > len(theirs)):
        return None
    return run.obs_dim - parent.obs_dim
