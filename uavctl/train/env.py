"""Training environments over the network model: batched core, PettingZoo and Gymnasium views.

Dynamics (one episode = the scenario's T instants):

- Reset: the UAVs start at the positions optimal at t = 0 (exhaustive search, cached); the UEs
  start at the scenario's fixed initial positions and walk with noise drawn from a per-episode
  walk seed.
- Instant t: the UEs are at their snapshot `ue[t]`. Every agent observes (UAV positions before
  anyone moves, `ue[t]`, t) and picks one of the five moves. The moves are then applied **one
  after another** in fleet order (the paper: "all UAV-BSs take actions one after another in a
  sequential manner"); a move of one step (`scenario.uav_step_m`) that would leave the area is
  clipped to its edge.
- Reward of agent j (our reading of the paper's Eq. 12): the paper reward (+1 rise / −0.2 same /
  −1 fall) of the sum-rate change that *its own move* causes, i.e. sum rate after agents 0..j
  moved minus sum rate after agents 0..j−1 moved, both on the same UE snapshot `ue[t]`. So each
  agent is credited only with what it did, and a "stay" (or a move clipped at the edge) scores
  exactly −0.2 (the energy penalty).
- Rewards use the mean channel (h = 1), as the planners decide on it; Rayleigh fading would only
  add noise to the sign of small changes. Reported sum rates (evaluation) use the scenario's
  fading, like every other planner.
- After the T-th instant the episode is truncated (a time limit, not a terminal state).

`BatchedMovementEnv` steps E episodes together as arrays (the training path). `UAVParallelEnv`
is the PettingZoo `ParallelEnv` (one agent per UAV) and `RoundRobinEnv` the single-agent
Gymnasium view (one agent per step, in fleet order) for other RL libraries; both wrap the batched
core with E = 1.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from uavctl.netmodel.links import LinkTables
from uavctl.netmodel.mobility import MOVE_NAMES, MOVES
from uavctl.netmodel.reward import REWARDS
from uavctl.policy.observation import ObservationSpec, encode_batch, observation_space

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

# PettingZoo and Gymnasium are the optional `rl` extra: the batched core works without them
try:
    from pettingzoo import ParallelEnv as _ParallelBase
except ImportError:  # pragma: no cover
    _ParallelBase = object  # type: ignore[assignment,misc]

FloatArray = NDArray[np.float64]
N_ACTIONS = len(MOVE_NAMES)


def training_walk_seed(seed: int, episode: int) -> int:
    """Walk seed of training episode `episode` of run `seed`; far from evaluation seeds (< 10⁶)."""
    return int(np.random.SeedSequence([seed, episode, 0x7EA1]).generate_state(1)[0]) + 1_000_000


class Potential:
    """Φ per agent on its step lattice, per instant, for a set of walks (rows): a shaping term
    F = γ_s·Φ_j(t + 1, p') − Φ_j(t, p) added to agent j's reward for its move p → p'.

    With γ_s = the learner's γ this is potential-based shaping (Ng, Harada & Russell 1999): the
    optimal policy is unchanged, only learning is guided. With γ_s = 1 (what `train` uses, see
    `uavctl.train.demos.load_potential`) F is the change the move makes to Φ itself, which *does*
    change the objective: it adds value beyond the learner's γ-horizon.

    `values[j]`: (rows, T + 1, ny_j, nx_j) float32; `origin_m[j]`: the lattice's cell (0, 0);
    a position maps to its nearest cell (clamped)."""

    def __init__(
        self, values: list[NDArray[np.float32]], origin_m: FloatArray, step_m: float, gamma: float
    ) -> None:
        self.values = values
        self.origin_m = np.asarray(origin_m, dtype=np.float64).reshape(-1, 2)
        self.step_m = float(step_m)
        self.gamma = float(gamma)

    def at(self, rows: NDArray[np.int64], j: int, t: int, xy_m: FloatArray) -> FloatArray:
        table = self.values[j]
        ny, nx = table.shape[2], table.shape[3]
        cell = np.rint((np.asarray(xy_m) - self.origin_m[j]) / self.step_m).astype(np.int64)
        i = np.clip(cell[:, 0], 0, nx - 1)
        k = np.clip(cell[:, 1], 0, ny - 1)
        t = min(int(t), table.shape[1] - 1)
        out = table[np.maximum(rows, 0), t, k, i].astype(np.float64)
        return np.where(rows >= 0, out, 0.0)

    def shaping(
        self, rows: NDArray[np.int64], j: int, t: int, before_m: FloatArray, after_m: FloatArray
    ) -> FloatArray:
        """(E,) γ·Φ_j(t + 1, after) − Φ_j(t, before); 0 for rows −1."""
        return self.gamma * self.at(rows, j, t + 1, after_m) - self.at(rows, j, t, before_m)


class BatchedMovementEnv:
    """E episodes stepped together: positions (E, M, 2), UE snapshots (E, U, 2), rewards (E, M).

    The network model's link tables (`LinkTables`, (E, U, M)) are kept per instant, so an
    agent's move recomputes only its own column: one instant costs about 2·M column evaluations
    of E·U links.
    """

    def __init__(
        self,
        scenario: Scenario,
        n_envs: int,
        observation: ObservationSpec,
        initial_uav_xy_m: FloatArray,
        instants: int | None = None,
        reward: str = "paper",
    ) -> None:
        if reward not in REWARDS:
            raise ValueError(f"unknown reward {reward!r}; known: {sorted(REWARDS)}")
        self.reward_fn = REWARDS[reward]
        self.scenario = scenario
        self.n_envs = int(n_envs)
        self.observation = observation
        self.network = scenario.network()
        self.n_uavs = scenario.n_uavs
        self.instants = int(instants or scenario.instants)
        self.step_m = scenario.uav_step_m
        self.area_hi_m = np.array([scenario.width_m, scenario.height_m])
        self.initial_uav_xy_m = np.asarray(initial_uav_xy_m, dtype=np.float64).reshape(-1, 2)
        if len(self.initial_uav_xy_m) != self.n_uavs:
            raise ValueError(f"need {self.n_uavs} initial UAV positions")
        self._mobility = scenario.mobility(self.instants)
        self.t = 0
        self.uav_xy_m = np.zeros((self.n_envs, self.n_uavs, 2))
        self.ue_traj_m = np.zeros((self.n_envs, self.instants, scenario.n_ues, 2))
        self._potential: Potential | None = None
        self._potential_rows = np.full(self.n_envs, -1, np.int64)  # −1: no shaping
        # share of each hop a UAV covers, per env (vehicles that stop short of their setpoint;
        # 1: they arrive, the paper's model)
        self.reach_fraction = np.ones(self.n_envs)

    def set_potential(self, potential: Potential | None, rows: NDArray[np.int64]) -> None:
        """Potential-based shaping for the next episodes: env e uses row `rows[e]` of
        `potential` (−1: none); each agent's reward gains γ·Φ(s') − Φ(s)."""
        self._potential = potential
        self._potential_rows = np.asarray(rows, np.int64).reshape(self.n_envs)

    # --- the network model on per-env UE sets -------------------------------------------------
    def _load_instant(self) -> None:
        ue = self.ue_traj_m[:, min(self.t, self.instants - 1)]
        self._ue = ue
        self._links = LinkTables.build(self.network, ue, self.uav_xy_m)
        self._current_bps: FloatArray | None = None  # sum rate of the current configuration

    def _sum_rate(self) -> FloatArray:
        # the network model's own link tables and SINR rule, so training and evaluation agree
        return self._links.sum_rate_bps()

    # --- episode API --------------------------------------------------------------------------
    def reset(self, walk_seeds: NDArray[np.int64] | list[int]) -> NDArray[np.float32]:
        """Start E episodes with the given walk seeds → observations (E, M, obs_dim)."""
        seeds = list(walk_seeds)
        if len(seeds) != self.n_envs:
            raise ValueError(f"need {self.n_envs} walk seeds, got {len(seeds)}")
        for e, s in enumerate(seeds):
            # same generator construction as Scenario.ue_trajectory: seed s is that walk
            rng = np.random.default_rng([int(s), 0x3A1C])
            self.ue_traj_m[e] = self._mobility.trajectory(self.scenario.seeds.ue_init, rng)
        self.uav_xy_m[:] = self.initial_uav_xy_m
        self.t = 0
        self._load_instant()
        return self.observe()

    def set_trajectories(self, ue_traj_m: FloatArray) -> NDArray[np.float32]:
        """Reset with given (E, T, U, 2) UE trajectories (evaluation on a fixed walk)."""
        self.ue_traj_m[:] = ue_traj_m
        self.uav_xy_m[:] = self.initial_uav_xy_m
        self.t = 0
        self._load_instant()
        return self.observe()

    def seek(self, t: int) -> NDArray[np.float32]:
        """Go on from instant t with the UAVs where they are → observations: a training window
        inside a longer horizon (the phase stays that of t)."""
        if not 0 <= t < self.instants:
            raise ValueError(f"instant {t} outside the horizon 0..{self.instants - 1}")
        self.t = int(t)
        self._load_instant()
        return self.observe()

    def observe(self) -> NDArray[np.float32]:
        t = min(self.t, self.instants - 1)
        instants = np.full(self.n_envs, t)
        lag = min(t, self.observation.past_instants)
        if self.observation.past_instants == 0:
            return encode_batch(self.observation, self.uav_xy_m, self._ue, instants)
        past = self.ue_traj_m[:, t - lag]
        lags = np.full(self.n_envs, lag)
        return encode_batch(self.observation, self.uav_xy_m, self._ue, instants, past, lags)

    def move_agent(self, j: int, actions_j: NDArray[np.int64]) -> FloatArray:
        """Apply agent j's moves (E,) on the current snapshot → its rewards (E,)."""
        before = self._sum_rate() if self._current_bps is None else self._current_bps
        new = np.clip(
            self.uav_xy_m[:, j] + MOVES[np.asarray(actions_j, dtype=np.int64)] * self.step_m,
            0.0,
            self.area_hi_m,
        )
        old = self.uav_xy_m[:, j].copy()
        if (self.reach_fraction != 1.0).any():  # as `evaluate --reach-fraction`: f of the hop
            new = old + self.reach_fraction[:, None] * (new - old)
        self.uav_xy_m[:, j] = new
        self._links.move_uav(j, new)
        self._current_bps = self._sum_rate()
        reward = self.reward_fn(before, self._current_bps)
        if self._potential is not None and (self._potential_rows >= 0).any():
            reward = reward + self._potential.shaping(self._potential_rows, j, self.t, old, new)
        return reward

    def finish_instant(self) -> tuple[FloatArray, bool]:
        """Close instant t (all agents moved) → (sum rate (E,) of t, mean channel; truncated)."""
        sum_rate_bps = self._sum_rate() if self._current_bps is None else self._current_bps
        self.t += 1
        truncated = self.t >= self.instants
        if not truncated:
            self._load_instant()
        return sum_rate_bps, truncated

    def step(
        self, actions: NDArray[np.int64]
    ) -> tuple[NDArray[np.float32], FloatArray, FloatArray, bool]:
        """(E, M) action indices → (next obs, rewards (E, M), sum rate (E,) at t, truncated)."""
        actions = np.asarray(actions, dtype=np.int64).reshape(self.n_envs, self.n_uavs)
        rewards = np.empty((self.n_envs, self.n_uavs))
        for j in range(self.n_uavs):
            rewards[:, j] = self.move_agent(j, actions[:, j])
        sum_rate_bps, truncated = self.finish_instant()
        return self.observe(), rewards, sum_rate_bps, truncated


# --- PettingZoo and Gymnasium views ------------------------------------------------------------


def _spaces(observation: ObservationSpec) -> tuple[Any, Any]:
    from gymnasium import spaces

    # each component's own bounds, from the encoder (uavctl.policy.observation)
    return observation_space(observation), spaces.Discrete(N_ACTIONS)


class UAVParallelEnv(_ParallelBase):  # type: ignore[misc,valid-type]
    """PettingZoo `ParallelEnv`: agents `uav_0..uav_{M−1}`, one DQN per UAV.

    `reset(seed=s)` draws the episode's walk seed from `s`; `options={"walk_seed": w}` uses walk
    `w` exactly (`w = scenario.seeds.walk` is the evaluation walk).
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "uavctl_movement_v1", "render_modes": []}

    def __init__(
        self,
        scenario: Scenario,
        initial_uav_xy_m: FloatArray,
        encoding: str = "xy",
        version: int = 1,
        instants: int | None = None,
        **encoder_params: Any,
    ) -> None:
        obs_spec = ObservationSpec.for_scenario(encoding, version, scenario, **encoder_params)
        self.core = BatchedMovementEnv(scenario, 1, obs_spec, initial_uav_xy_m, instants)
        self.possible_agents = [f"uav_{j}" for j in range(scenario.n_uavs)]
        self.agents: list[str] = []
        self._obs_space, self._act_space = _spaces(obs_spec)
        self.render_mode = None
        self._rng = np.random.default_rng()

    def observation_space(self, agent: str) -> Any:
        return self._obs_space

    def action_space(self, agent: str) -> Any:
        return self._act_space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, dict[str, Any]]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        walk = (options or {}).get("walk_seed")
        if walk is None:
            walk = int(self._rng.integers(1_000_000, 2**31))
        obs = self.core.reset([int(walk)])[0]
        self.agents = list(self.possible_agents)
        return {a: obs[j] for j, a in enumerate(self.agents)}, {a: {} for a in self.agents}

    def step(self, actions: dict[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        acts = np.array([[int(actions.get(a, 4)) for a in self.possible_agents]])
        obs, rew, sr, truncated = self.core.step(acts)
        agents = self.possible_agents
        observations = {a: obs[0, j] for j, a in enumerate(agents)}
        rewards = {a: float(rew[0, j]) for j, a in enumerate(agents)}
        terms = {a: False for a in agents}
        truncs = {a: truncated for a in agents}
        infos = {a: {"sum_rate_bps": float(sr[0])} for a in agents}
        if truncated:
            self.agents = []
        return observations, rewards, terms, truncs, infos

    def render(self) -> None:
        return None

    def close(self) -> None:
        return None


def make_round_robin_env(
    scenario: Scenario,
    initial_uav_xy_m: FloatArray,
    encoding: str = "xy",
    version: int = 1,
    instants: int | None = None,
    **encoder_params: Any,
) -> Any:
    """Single-agent Gymnasium view (`RoundRobinEnv`), built lazily: gymnasium stays optional."""
    import gymnasium as gym
    from gymnasium import spaces

    class RoundRobinEnv(gym.Env):
        """One UAV acts per step, in fleet order; M steps make one instant.

        Observation: the acting UAV's encoded observation (of the fleet as it is after the moves
        before it in this instant) followed by a one-hot of its index, so that one shared network
        can tell the UAVs apart. Reward: that UAV's own reward as defined above, at once. An
        episode has T·M steps and is truncated (time limit) at the end.
        """

        metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

        def __init__(self) -> None:
            obs_spec = ObservationSpec.for_scenario(encoding, version, scenario, **encoder_params)
            self.core = BatchedMovementEnv(scenario, 1, obs_spec, initial_uav_xy_m, instants)
            self.m = scenario.n_uavs
            base, _ = _spaces(obs_spec)
            self.observation_space = spaces.Box(
                np.concatenate([base.low, np.zeros(self.m, np.float32)]),
                np.concatenate([base.high, np.ones(self.m, np.float32)]),
                dtype=np.float32,
            )
            self.action_space = spaces.Discrete(N_ACTIONS)
            self._agent = 0
            self._obs: NDArray[np.float32] = np.zeros((self.m, obs_spec.obs_dim), np.float32)

        def _current(self) -> NDArray[np.float32]:
            j = self._agent
            one_hot = np.zeros(self.m, np.float32)
            one_hot[j] = 1.0
            return np.concatenate([self._obs[j], one_hot]).astype(np.float32)

        def reset(
            self, *, seed: int | None = None, options: dict[str, Any] | None = None
        ) -> tuple[NDArray[np.float32], dict[str, Any]]:
            super().reset(seed=seed)
            walk = (options or {}).get("walk_seed")
            if walk is None:
                walk = int(self.np_random.integers(1_000_000, 2**31))
            self._obs = self.core.reset([int(walk)])[0]
            self._agent = 0
            return self._current(), {}

        def step(self, action: int) -> tuple[NDArray[np.float32], float, bool, bool, dict]:
            j = self._agent
            reward = float(self.core.move_agent(j, np.array([int(action)]))[0])
            info: dict[str, Any] = {"agent": j}
            truncated = False
            self._agent += 1
            if self._agent == self.m:
                sr, truncated = self.core.finish_instant()
                info["sum_rate_bps"] = float(sr[0])
                self._agent = 0
            # the next UAV observes the fleet as it is now (after the moves before it)
            self._obs = self.core.observe()[0]
            return self._current(), reward, False, bool(truncated), info

    return RoundRobinEnv()
