"""Flight-in-the-loop learning: a DQN bundle keeps learning from the rewards of flown instants.

`uavctl run --learn` builds an `OnlineLearner` from the policy bundle it flies. Per instant the
controller hands it one transition per agent,

    (obs_t, a_t, r_t, obs_{t+1})   obs from the REPORTED positions at the start of instant t and
                                   of instant t+1 (with the UEs of t and t+1), a_t the action
                                   flown (ε-greedy), r_t the network model's reward on the
                                   reported positions (`sequential_rewards`), the one the
                                   bundle was trained with (its `training.reward`),

and a worker thread takes the gradient steps (the paper's Algorithm 1: replay memory, target net
copied every C steps, ε-greedy) within a per-instant compute budget, so the setpoint stream and the
control loop never wait for it. Updates that do not fit the budget before the next transition
arrives are dropped and counted (`updates_dropped`, `behind` in `learning.csv`), never queued.

The transition of instant t is completed at the start of instant t+1, so a run of T instants
gives T − 1 transitions per agent; an agent whose link was not `ok` at t or t+1 contributes none
(its move was replaced by "stay"). `uavctl.train.from_runs` rebuilds exactly these transitions
from a run directory.

The learned weights are written as a new bundle (every K instants and at the end) whose
policy.json `provenance` names the parent bundle (path + hashes), the runs, the number of flown
transitions and the settings used.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import os
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavctl.netmodel.reward import REWARDS
from uavctl.policy.bundle import POLICY_JSON, WEIGHTS_FILE, PolicyBundle, save_bundle
from uavctl.policy.observation import ENCODERS
from uavctl.train.dqn import Args, args_from_json, make_args
from uavctl.train.td import NStepWindow, TDLearner

LEARNING_CSV = "learning.csv"
TRANSITIONS_NPZ = "transitions.npz"
# The bundle's `learning_starts` (paper: 200) is sized for simulated episodes; a flight has tens
# of transitions per agent, so online learning starts after this many unless overridden.
ONLINE_LEARNING_STARTS = 16
DEFAULT_BUDGET_MS_PER_INSTANT = 100.0
RECORDED_REWARD = "paper"  # what the controller records as `uavN_reward` for every flown instant
# measured on / done to the parent, so never inherited by a bundle learned from it (`files`:
# the parent's extra files, e.g. its training curve, are not copied)
PARENT_ONLY_FIELDS = ("results", "command", "export_command", "training_progress", "files")
STRUCTURAL_FIELDS = (
    "format",
    "format_version",
    "name",
    "network",
    "observation",
    "actions",
    "n_uavs",
    "weights",
    "onnx",
)


# Args fields that describe the bundle (its observation and network), not how it learns: an
# override of one of them would not fit the bundle's weights
STRUCTURAL_ARGS = frozenset(
    {
        "preset",
        "scenario",
        "instants",
        "encoding",
        "encoding_version",
        "hidden_sizes",
        "activation",
        "n_envs",
        "episodes",
        "out_dir",
        "run_name",
        "resume",
        "command",
        "resume_commands",
    }
    # every encoder's own parameters (grid_cells, patch_cells, …) shape the observation too
    | {
        name
        for enc in ENCODERS.values()
        for name in (f.name for f in dataclasses.fields(enc.Params))
    }
)


@dataclass
class LearnSettings:
    """What online / from-runs learning uses: the bundle's own training `Args` (so `n_step`,
    `gamma`, `double_dqn`, … are the ones it was trained with) plus the two settings that only
    exist in flight. Overrides name an `Args` field or one of those two."""

    args: Args
    epsilon: float  # ε of the ε-greedy flight (default: the bundle's final ε)
    budget_ms_per_instant: float = DEFAULT_BUDGET_MS_PER_INSTANT

    @classmethod
    def from_bundle(cls, bundle: PolicyBundle, **overrides: Any) -> LearnSettings:
        if bundle.training_settings:
            args = args_from_json(bundle.training_settings)
        else:  # a bundle without a training record learns with the paper's settings
            args = make_args("paper")
        known = _overridable()
        unknown = set(overrides) - set(known)
        if unknown:
            raise ValueError(
                f"unknown learning setting(s) {sorted(unknown)}; known: {sorted(known)}"
            )
        own = {k: overrides.pop(k) for k in ("epsilon", "budget_ms_per_instant") if k in overrides}
        # sized for simulated episodes; a flight has tens of transitions per agent
        overrides.setdefault("learning_starts", min(args.learning_starts, ONLINE_LEARNING_STARTS))
        args = dataclasses.replace(args, **overrides)
        if args.reward not in REWARDS:
            raise ValueError(
                f"{bundle.path}: training.reward = {args.reward!r} is not a known reward; "
                f"known: {sorted(REWARDS)}"
            )
        return cls(
            args=args,
            epsilon=float(own.get("epsilon", args.epsilon_end)),
            **{k: v for k, v in own.items() if k != "epsilon"},
        )

    def to_json(self) -> dict[str, Any]:
        """Flat record (provenance, summary): the Args fields and the flight-only settings."""
        return {
            **asdict(self.args),
            "epsilon": self.epsilon,
            "budget_ms_per_instant": self.budget_ms_per_instant,
        }


def _overridable() -> dict[str, str]:
    """Setting name → type name of everything `--learn-set KEY=VALUE` may set."""
    types = {f.name: str(f.type) for f in dataclasses.fields(Args) if f.name not in STRUCTURAL_ARGS}
    types.update({"epsilon": "float", "budget_ms_per_instant": "float"})
    return types


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """`KEY=VALUE` strings (CLI `--learn-set`) → typed LearnSettings overrides."""
    types = _overridable()
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in types:
            raise ValueError(
                f"--learn-set {item!r}: expected KEY=VALUE, KEY one of {sorted(types)}"
            )
        kind = types[key]
        try:
            if kind == "bool":
                out[key] = value.strip().lower() in ("1", "true", "yes", "on")
            elif kind == "int":
                out[key] = int(value)
            elif kind == "float":
                out[key] = float(value)
            elif kind.startswith("tuple"):
                out[key] = tuple(int(v) for v in value.replace(",", " ").split())
            else:
                out[key] = value
        except ValueError:
            raise ValueError(f"--learn-set {item!r}: {key} must be of type {kind}") from None
    return out


class FlownTransitionLearner:
    """The TD learner fed one agent's flown transition at a time, n-step windows per agent."""

    def __init__(
        self, bundle: PolicyBundle, settings: LearnSettings, capacity: int | None = None
    ) -> None:
        import torch

        torch.set_num_threads(1)  # tiny nets; leave the cores to the sim and the controller
        self.settings = settings
        self.td = TDLearner.from_bundle(bundle, settings.args, capacity=capacity)
        self.windows = [
            NStepWindow(settings.args.n_step, settings.args.gamma) for _ in range(bundle.n_uavs)
        ]

    def add(
        self, instant: int, agent: int, obs: Any, action: int, reward: float, next_obs: Any
    ) -> None:
        """Agent `agent`'s transition of `instant`; a gap in its instants restarts its window."""
        full = self.windows[agent].push(obs, int(action), float(reward), next_obs, key=instant)
        if full is not None:
            self.td.memory.add_one(agent, *full)

    @property
    def update_step(self) -> int:
        return self.td.update_step

    @property
    def last_loss(self) -> float:
        return self.td.last_loss

    @property
    def last_anchor_loss(self) -> float:
        """Mean (Q − Q_parent)² of the last update; NaN without an anchor."""
        return self.td.last_anchor_loss

    def replay_size_min(self) -> int:
        return int(self.td.memory.size.min())

    def update(self) -> bool:
        return self.td.update()

    def numpy_weights(self) -> list[tuple[NDArray[np.float32], NDArray[np.float32]]]:
        return self.td.numpy_weights()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def parent_record(bundle: PolicyBundle) -> dict[str, Any]:
    """Path and hashes of the bundle a fine-tuned one starts from."""
    root = bundle.path
    if root is None:
        return {"path": None}
    return {
        "path": str(root),
        "name": bundle.metadata.get("name"),
        "policy_json_sha256": _sha256(root / POLICY_JSON),
        "weights_sha256": _sha256(root / WEIGHTS_FILE),
    }


def _json_safe(value: Any) -> Any:
    """NaN/inf → None: a parent's policy.json may hold NaN, save_bundle writes strict JSON."""
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def write_learned_bundle(
    out_dir: str | Path,
    parent: PolicyBundle,
    weights: list[tuple[NDArray[np.float32], NDArray[np.float32]]],
    provenance: dict[str, Any],
) -> Path:
    """A bundle with the parent's metadata, new weights and a `provenance` record.

    What was measured on or done to the parent (`PARENT_ONLY_FIELDS`: its results, training
    command, export command, training progress) is not copied: the learned bundle records its
    own command (the provenance's) and has no `results` until they are measured on it
    (`uavctl.train.evaluate.record_results`); the parent's stay reachable via its hashes.
    """
    meta = {
        k: _json_safe(v)
        for k, v in parent.metadata.items()
        if k not in STRUCTURAL_FIELDS and k not in PARENT_ONLY_FIELDS
    }
    meta["results"] = {}
    meta["command"] = list(provenance.get("command") or [])
    meta["export_command"] = []
    earlier = parent.metadata.get("provenance")
    prov = {**provenance, "parent": parent_record(parent)}
    if earlier is not None:
        prov["parent_provenance"] = earlier  # the chain of fine-tunings stays readable
    meta["provenance"] = prov
    return save_bundle(out_dir, parent.network, parent.observation, weights, meta)


class OnlineLearner:
    """Transitions in, gradient steps in a worker thread, bundles out. Thread-safe by one lock."""

    def __init__(
        self,
        bundle: PolicyBundle,
        settings: LearnSettings,
        out_dir: str | Path,
        run_dir: str | Path,
        every_k_instants: int = 0,
        command: list[str] | None = None,
    ) -> None:
        self.parent = bundle
        # the parent as loaded, before the planner's copy starts to change
        self.parent_weights = [(w.copy(), b.copy()) for w, b in bundle.weights]
        self.settings = settings
        self.out_dir = Path(out_dir)
        self.run_dir = Path(run_dir)
        self.every_k = every_k_instants
        self.command = command or []
        self.updater = FlownTransitionLearner(bundle, settings)
        self.n_agents = bundle.n_uavs
        self.explore_rng = np.random.default_rng([settings.args.seed, 0xE95])
        self.transitions = 0
        self._log: list[tuple[int, int, NDArray[Any], int, float, NDArray[Any]]] = []
        self._lock = threading.Lock()
        self._wake = threading.Condition()
        self._pending = 0  # gradient steps asked for the current instant
        self._window_start = time.perf_counter()
        self._stop = False
        self.updates_done = 0
        self.updates_dropped = 0
        self.instants_behind = 0
        self.busy_s_window = 0.0
        self.busy_s_total = 0.0
        self._window_updates = 0
        self.bundles_written: list[str] = []
        self.last_explored = np.zeros(self.n_agents, bool)
        self._csv_fh: Any = None
        self._csv: Any = None
        self._worker = threading.Thread(target=self._work, name="online-learner", daemon=True)
        self._worker.start()

    # --- acting ---
    def explore(self, greedy_actions: NDArray[Any], n_actions: int = 5) -> NDArray[np.int64]:
        """ε-greedy over the planner's greedy actions; the controller still clamps the result."""
        greedy = np.asarray(greedy_actions, dtype=np.int64)
        explore = self.explore_rng.random(greedy.shape) < self.settings.epsilon
        random = self.explore_rng.integers(0, n_actions, greedy.shape)
        self.last_explored = explore
        return np.where(explore, random, greedy).astype(np.int64)

    def weights(self) -> list[tuple[NDArray[np.float32], NDArray[np.float32]]]:
        with self._lock:
            return self.updater.numpy_weights()

    # --- learning ---
    def add_transitions(
        self,
        instant: int,
        obs: NDArray[Any],
        actions: NDArray[Any],
        rewards: NDArray[Any],
        next_obs: NDArray[Any],
        valid: NDArray[np.bool_],
    ) -> dict[str, Any]:
        """Store instant t's transition of every valid agent and ask for this instant's updates.

        Returns the stats of the window that just ended (the previous instant's updates)."""
        with self._wake:
            behind = self._pending > 0
            dropped = self._pending
            self._pending = self.settings.args.updates_per_instant
            window = {
                "updates_done": self._window_updates,
                "updates_dropped": dropped,
                "behind": int(behind),
                "learner_ms": 1e3 * self.busy_s_window,
            }
            self.updates_dropped += dropped
            self.instants_behind += int(behind)
            self._window_updates = 0
            self.busy_s_window = 0.0
            self._window_start = time.perf_counter()
            with self._lock:
                for j in range(self.n_agents):
                    if not valid[j]:
                        continue
                    self.updater.add(
                        instant, j, obs[j], int(actions[j]), float(rewards[j]), next_obs[j]
                    )
                    self._log.append(
                        (
                            instant,
                            j,
                            np.asarray(obs[j]).copy(),
                            int(actions[j]),
                            float(rewards[j]),
                            np.asarray(next_obs[j]).copy(),
                        )
                    )
                    self.transitions += 1
            self._wake.notify()
        return window

    def _work(self) -> None:
        budget_s = self.settings.budget_ms_per_instant / 1e3
        while True:
            with self._wake:
                while self._pending <= 0 and not self._stop:
                    self._wake.wait()
                if self._stop:
                    return
                if time.perf_counter() - self._window_start > budget_s:
                    # out of budget for this instant: sleep until the next transition, which
                    # counts what is left as dropped
                    self._wake.wait()
                    continue
            t0 = time.perf_counter()
            with self._lock:
                did = self.updater.update()
            dt = time.perf_counter() - t0
            with self._wake:
                self.busy_s_window += dt
                self.busy_s_total += dt
                if did:
                    self._window_updates += 1
                    self.updates_done += 1
                # not ready (too few transitions) counts as done: nothing is lost by waiting
                self._pending = max(0, self._pending - 1)
            time.sleep(0)  # let the control loop and the streamer have the GIL

    def drain(self, timeout_s: float = 5.0) -> None:
        """Wait for the updates asked for so far (the end of a run, tests)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._wake:
                if self._pending <= 0:
                    return
            time.sleep(0.005)

    # --- records ---
    def open_log(self, run_dir: Path, n_agents: int) -> None:
        cols = [
            "instant",
            "transitions",
            "replay_size_min",
            "gradient_steps",
            "updates_done",
            "updates_dropped",
            "behind",
            "learner_ms",
            "td_loss",
            "anchor_loss",
            "epsilon",
            *[f"uav{j}_explored" for j in range(n_agents)],
            "bundle_written",
        ]
        self._csv_fh = open(run_dir / LEARNING_CSV, "w", newline="")  # noqa: SIM115
        self._csv = csv.DictWriter(self._csv_fh, fieldnames=cols)
        self._csv.writeheader()
        self._csv_fh.flush()

    def log_instant(
        self, instant: int, window: dict[str, Any], explored: NDArray[Any], bundle_written: str = ""
    ) -> None:
        if self._csv is None:
            return
        anchor = self.updater.last_anchor_loss
        row = {
            "instant": instant,
            "transitions": self.transitions,
            "replay_size_min": self.updater.replay_size_min(),
            "gradient_steps": self.updater.update_step,
            **window,
            "td_loss": "" if not np.isfinite(self.updater.last_loss) else self.updater.last_loss,
            "anchor_loss": "" if not np.isfinite(anchor) else anchor,
            "epsilon": self.settings.epsilon,
            "bundle_written": bundle_written,
        }
        for j, e in enumerate(np.asarray(explored)):
            row[f"uav{j}_explored"] = int(bool(e))
        self._csv.writerow(row)
        self._csv_fh.flush()
        os.fsync(self._csv_fh.fileno())

    def stats(self) -> dict[str, Any]:
        return {
            "transitions": self.transitions,
            "gradient_steps": self.updater.update_step,
            "updates_dropped": self.updates_dropped,
            "instants_behind": self.instants_behind,
            "learner_busy_s": self.busy_s_total,
            "bundles_written": list(self.bundles_written),
            "out": str(self.out_dir),
            "settings": self.settings.to_json(),
        }

    def provenance(self, instants_flown: int, final: bool) -> dict[str, Any]:
        return {
            "kind": "online (uavctl run --learn)",
            "runs": [str(self.run_dir)],
            "flown_transitions": self.transitions,
            "instants_flown": instants_flown,
            "gradient_steps": self.updater.update_step,
            "final": final,
            "settings": self.settings.to_json(),
            "command": self.command,
            "created_unix_s": round(time.time(), 3),
        }

    def save(self, instants_flown: int, final: bool) -> Path:
        out = write_learned_bundle(
            self.out_dir, self.parent, self.weights(), self.provenance(instants_flown, final)
        )
        self.bundles_written.append(str(out))
        return out

    def save_transitions(self, path: Path) -> None:
        """Every stored transition in arrival order (tests compare `from_runs` against it)."""
        with self._lock:
            log = list(self._log)
        dim = self.parent.network.obs_dim
        np.savez(
            path,
            instant=np.array([x[0] for x in log], np.int64),
            agent=np.array([x[1] for x in log], np.int64),
            obs=np.array([x[2] for x in log], np.float32).reshape(-1, dim),
            action=np.array([x[3] for x in log], np.int64),
            reward=np.array([x[4] for x in log], np.float32),
            next_obs=np.array([x[5] for x in log], np.float32).reshape(-1, dim),
        )

    def close(self) -> None:
        with self._wake:
            self._stop = True
            self._wake.notify()
        self._worker.join(timeout=5.0)
        if self._csv_fh is not None and not self._csv_fh.closed:
            self._csv_fh.close()


def settings_json(settings: LearnSettings) -> str:
    return json.dumps(settings.to_json(), sort_keys=True)
