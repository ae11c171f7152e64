"""`uavctl train --from-runs`: recorded flights are a replay buffer; fine-tune a bundle on them.

A run directory holds, per completed instant t, the reported positions at the start of the
instant (`uavN_start_{x,y}_m`), the action flown (`uavN_action`), the reward from the network
model on the reported positions (`uavN_reward`: the paper's; from run format 3 also the
sequential stages' sum rates, from which the bundle's own reward is recomputed), the link
state (`uavN_link`) and the UEs (`ue_xy_m.npy`). The transitions are exactly those
`run --learn` stores:

    obs_t      = encode(start_xy[t],   ue[t],   t)
    next_obs_t = encode(start_xy[t+1], ue[t+1], t+1)      for consecutive completed instants,

for every agent whose link was `ok` at t and t+1 (T − 1 per agent for a clean run of T instants).
Values are read back bit for bit: the CSV stores floats with `repr`, the UEs in `.npy`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavctl.netmodel.reward import REWARDS
from uavctl.policy import PolicyBundle, load_bundle
from uavctl.policy.observer import BundleObserver
from uavctl.recording import RUN_JSON, SCENARIO_COPY, load_run, sha256_file
from uavctl.train.online import (
    RECORDED_REWARD,
    FlownTransitionLearner,
    LearnSettings,
    write_learned_bundle,
)


class RunTransitionsError(ValueError):
    """A run directory cannot be used as a replay buffer for this bundle."""


@dataclass
class Transitions:
    """Flat arrays, one entry per (instant, agent) transition, in (instant, agent) order."""

    instant: NDArray[np.int64]
    agent: NDArray[np.int64]
    obs: NDArray[np.float32]
    action: NDArray[np.int64]
    reward: NDArray[np.float32]
    next_obs: NDArray[np.float32]

    def __len__(self) -> int:
        return int(self.instant.shape[0])

    @staticmethod
    def concat(parts: list[Transitions], obs_dim: int) -> Transitions:
        if not parts:
            empty_obs = np.zeros((0, obs_dim), np.float32)
            e = np.zeros(0, np.int64)
            return Transitions(e, e, empty_obs, e, np.zeros(0, np.float32), empty_obs)
        return Transitions(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in Transitions.fields())
        )

    @staticmethod
    def fields() -> tuple[str, ...]:
        return ("instant", "agent", "obs", "action", "reward", "next_obs")


def _reward_reader(
    run_dir: str | Path, record: Any, bundle: PolicyBundle
) -> Callable[[dict[str, str], int], float]:
    """(row, agent) → the bundle's own reward of that agent's move in that recorded instant."""
    reward = LearnSettings.from_bundle(bundle).args.reward
    if reward == RECORDED_REWARD:
        return lambda row, j: float(row[f"uav{j}_reward"])
    columns = ["sum_rate_before_moves_bps"]
    columns += [f"uav{j}_sum_rate_after_move_bps" for j in range(record.n_uavs)]
    recorded = set(record.rows[0]) if record.rows else set(columns)
    missing = [c for c in columns if c not in recorded]
    if missing:
        raise RunTransitionsError(
            f"{run_dir}: bundle {bundle.path} learns with reward {reward!r}, which needs the "
            f"stages' sum rates (instants.csv from run format 3); this run has no {missing[0]} "
            f"(format_version = {record.run.get('format_version')}: the {RECORDED_REWARD!r} "
            "reward only)"
        )
    fn = REWARDS[reward]

    def reward_of(row: dict[str, str], j: int) -> float:
        before = columns[j]  # the sum rate with UAVs 0..j−1 moved
        return float(fn(float(row[before]), float(row[columns[j + 1]])))

    return reward_of


def run_scenario(run_dir: str | Path, run: dict[str, Any], bundle: PolicyBundle) -> Any:
    """The scenario a run flew, from its copy (`scenario.toml`), checked against the content
    hash in its run.json: what an encoder that scores moves with the network model needs."""
    from uavctl.scenario import load_scenario

    spec = bundle.observation
    path = Path(run_dir) / SCENARIO_COPY
    why = (
        f"bundle {bundle.path} (observation.encoding = {spec.encoding!r} v{spec.version}) scores "
        "moves with the flown scenario's network model"
    )
    if not path.is_file():
        raise RunTransitionsError(f"{run_dir}: no {SCENARIO_COPY}, and {why}")
    scenario = load_scenario(path)
    recorded = (run.get("scenario") or {}).get("content_hash")
    if recorded != scenario.content_hash:
        raise RunTransitionsError(
            f"{path}: content hash {scenario.content_hash} is not run.json scenario.content_hash "
            f"= {recorded!r}; {why}, so it must be the scenario flown"
        )
    return scenario


def load_transitions(run_dir: str | Path, bundle: PolicyBundle) -> Transitions:
    """The (obs, action, reward, next obs) of every agent and consecutive pair of instants."""
    record = load_run(run_dir)
    if record.n_uavs != bundle.n_uavs:
        raise RunTransitionsError(
            f"{run_dir}: run has {record.n_uavs} UAVs, bundle {bundle.path} has {bundle.n_uavs}"
        )
    if record.ue_xy_m is None:
        raise RunTransitionsError(f"{run_dir}: no ue_xy_m.npy (UE positions)")
    n = min(len(record.rows), len(record.ue_xy_m))
    if n and any(r[f"uav{j}_action"] == "" for r in record.rows[:n] for j in range(record.n_uavs)):
        raise RunTransitionsError(f"{run_dir}: no actions recorded (not a dqn:PATH run)")
    reward_of = _reward_reader(run_dir, record, bundle)
    instants = record.instants[:n]
    start = record.positions("start")[:n, :, :2]
    spec = bundle.observation
    if spec.encoder.uses_network:  # `ego` v3: the moves scored as in flight, on its scenario
        spec = spec.with_scenario_model(run_scenario(run_dir, record.run, bundle))
    observer = BundleObserver(bundle, spec)  # as the bundle saw them in flight (its forecast)
    ue = record.ue_xy_m
    obs = [observer.observe(start[i], ue[i], int(instants[i])) for i in range(n)]
    parts: dict[str, list[Any]] = {f: [] for f in Transitions.fields()}
    for i in range(n - 1):
        if instants[i + 1] != instants[i] + 1:
            continue  # not consecutive: no next observation for this one
        row, nxt = record.rows[i], record.rows[i + 1]
        for j in range(record.n_uavs):
            if row[f"uav{j}_link"] != "ok" or nxt[f"uav{j}_link"] != "ok":
                continue  # the move was replaced by "stay": not the agent's action
            parts["instant"].append(int(instants[i]))
            parts["agent"].append(j)
            parts["obs"].append(obs[i][j])
            parts["action"].append(int(row[f"uav{j}_action"]))
            parts["reward"].append(reward_of(row, j))
            parts["next_obs"].append(obs[i + 1][j])
    if not parts["instant"]:
        return Transitions.concat([], spec.obs_dim)
    return Transitions(
        np.array(parts["instant"], np.int64),
        np.array(parts["agent"], np.int64),
        np.array(parts["obs"], np.float32).reshape(-1, spec.obs_dim),
        np.array(parts["action"], np.int64),
        np.array(parts["reward"], np.float32),
        np.array(parts["next_obs"], np.float32).reshape(-1, spec.obs_dim),
    )


@dataclass
class FromRunsResult:
    out: Path
    transitions: int
    gradient_steps: int
    wall_s: float
    mean_td_loss_last: float


def train_from_runs(
    run_dirs: list[str | Path],
    init: str | Path,
    out: str | Path,
    gradient_steps: int | None = None,
    overrides: dict[str, Any] | None = None,
    command: list[str] | None = None,
) -> FromRunsResult:
    """Fine-tune bundle `init` offline on the runs' transitions; write bundle `out`.

    Default `gradient_steps`: the bundle's updates_per_instant × transitions per agent × 10 (a
    flight has few transitions; ten passes over them in expectation)."""
    bundle = load_bundle(init)
    if Path(out).resolve() == Path(init).resolve():
        raise ValueError("--out must not be the --init bundle")
    settings = LearnSettings.from_bundle(bundle, **(overrides or {}))
    per_run = [load_transitions(r, bundle) for r in run_dirs]
    data = Transitions.concat(per_run, bundle.network.obs_dim)
    if len(data) == 0:
        raise RunTransitionsError("the runs hold no usable transitions")
    per_agent = np.bincount(data.agent, minlength=bundle.n_uavs)
    # every flown transition fits: the memory is the recorded data, nothing is evicted
    updater = FlownTransitionLearner(bundle, settings, capacity=max(int(per_agent.max()), 1))
    # run by run, in (instant, agent) order: each agent's n-step window restarts at every gap
    for part in per_run:
        for w in updater.windows:
            w.reset()
        for k in range(len(part)):
            updater.add(
                int(part.instant[k]),
                int(part.agent[k]),
                part.obs[k],
                int(part.action[k]),
                float(part.reward[k]),
                part.next_obs[k],
            )
    steps = gradient_steps or 10 * settings.args.updates_per_instant * int(per_agent.max())
    t0 = time.perf_counter()
    losses = []
    for _ in range(steps):
        if updater.update():
            losses.append(updater.last_loss)
    wall_s = time.perf_counter() - t0
    runs = []
    for r, part in zip(run_dirs, per_run, strict=True):
        runs.append(
            {
                "path": str(r),
                "run_json_sha256": sha256_file(Path(r) / RUN_JSON),
                "transitions": len(part),
            }
        )
    provenance = {
        "kind": "offline (uavctl train --from-runs)",
        "runs": runs,
        "flown_transitions": len(data),
        "flown_transitions_per_agent": per_agent.tolist(),
        "gradient_steps": updater.update_step,
        "settings": settings.to_json(),
        "command": command or [],
        "created_unix_s": round(time.time(), 3),
    }
    path = write_learned_bundle(out, bundle, updater.numpy_weights(), provenance)
    tail = losses[-50:]
    return FromRunsResult(
        path, len(data), updater.update_step, wall_s, float(np.mean(tail)) if tail else np.nan
    )
