"""Training one fleet-agnostic policy: a deep set shared by every UAV, over random fleets.

    uavctl train --preset dqn-fleet --seed 1 --max-wall-s 1800
    uavctl train --resume runs/<run>/checkpoint.pt --max-wall-s 3600   # continue, bit for bit
    uavctl export runs/<run>/checkpoint.pt --out policies/dqn-fleet

Every episode batch draws a new scenario (`random_fleet_tree`): fleet size, UE count and area
side log-uniform in the `fleet_*` ranges of `Args`, a GBS layout (one central, a regular grid,
or a few at random), a crowd motion of the `uavctl.variants` family redrawn on that area, and a
start for the UAVs (uniform over the area, or on random users). It flies a window of
`fleet_window_instants` instants from a random start inside the horizon (so every phase is
seen) through `BatchedMovementEnv` with the rate-change reward (× M/4, clipped to ±10: one
move's relative change shrinks with the fleet size); every UAV's transitions go
into one replay memory of the one `TDLearner`, whose network is the deep set
(`uavctl.policy.deepset`). The bundle records the ranges trained on (`trained_ranges`), and
`load_bundle` refuses scenarios outside them.

Validation fleets are drawn from their own index space (`VALIDATION_INDEX_BASE` + seed), never
the scenarios results are reported on (paper, large, huge); the score is the mean over them of
the greedy sum rate divided by that of the UAVs held at their start.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import json
import math
import time
import tomllib
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.netmodel.reward import fleet_scaled
from uavctl.scenario import SCENARIO_DIR, Scenario, parse_scenario

# 2: + the learner's optimizer, target net, replay and generator, the numpy generator, the loop's
# counters and best weights and the scalars' length: what `--resume` needs. 1 exports only.
CHECKPOINT_FORMAT = "uavctl-fleet-checkpoint-2"
OLD_CHECKPOINT_FORMATS = ("uavctl-fleet-checkpoint-1",)
EXPORT_FORMATS = (*OLD_CHECKPOINT_FORMATS, CHECKPOINT_FORMAT)
TRAIN_INDEX_BASE = 0
VALIDATION_INDEX_BASE = 5_000_000  # validation fleets: never drawn for training
_FLEET_TAG = 0xF1EE7


def _loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def random_fleet_tree(args: Any, index: int) -> dict[str, Any]:
    """The TOML tree of random training scenario `index` (deterministic in (index, tag))."""
    from uavctl.variants import variant_tree

    rng = np.random.default_rng([int(index), _FLEET_TAG])
    tree = tomllib.loads((SCENARIO_DIR / "paper.toml").read_text(encoding="utf-8"))
    lo, hi = args.fleet_min_area_m, args.fleet_max_area_m
    width = round(_loguniform(rng, lo, hi) / 100.0) * 100.0
    height = float(np.clip(round(width * rng.choice([1.0, 1.0, 0.75, 1.25]) / 100) * 100, lo, hi))
    n_uavs = round(_loguniform(rng, args.fleet_min_uavs, args.fleet_max_uavs))
    n_ues = round(_loguniform(rng, args.fleet_min_ues, args.fleet_max_ues))
    tree["name"] = f"fleet-{index}"
    tree["area"] = {"width_m": width, "height_m": height}
    tree["time"] = {**tree["time"], "instants": int(args.fleet_instants)}
    # GBS layout: one in the centre, a regular grid (one per ~16 km²), or a few at random
    layout = str(rng.choice(["centre", "grid", "random"]))
    if layout == "centre":
        gbs = [[width / 2, height / 2]]
    elif layout == "grid":
        kx = max(1, round(width / 4000.0))
        ky = max(1, round(height / 4000.0))
        gbs = [
            [(i + 0.5) * width / kx, (j + 0.5) * height / ky] for j in range(ky) for i in range(kx)
        ]
    else:
        n = int(rng.integers(1, max(2, round(width * height / 16e6)) + 1))
        gbs = rng.uniform([0, 0], [width, height], (n, 2)).tolist()
    tree["gbs"] = [{"x_m": float(x), "y_m": float(y), "tx_dbm": 40.0} for x, y in gbs]
    launch = rng.uniform([0, 0], [width, height], (n_uavs, 2))
    tree["uavs"] = {**tree["uavs"], "count": n_uavs, "launch_xy_m": launch.round(1).tolist()}
    tree["ues"] = {**tree["ues"], "count": n_ues}
    tree["planning"] = {"grid_size": 8}
    tree = variant_tree(int(index), base=tree)  # a crowd motion redrawn on this area
    tree["name"] = f"fleet-{index}"
    tree["description"] = (
        f"random fleet #{index}: {n_uavs} UAVs, {n_ues} UEs, {width:g}×{height:g} m, "
        f"{len(gbs)} GBS ({layout}); " + tree["description"]
    )
    return tree


def random_fleet_scenario(args: Any, index: int) -> Scenario:
    return parse_scenario(copy.deepcopy(random_fleet_tree(args, index)), source=f"fleet#{index}")


def random_start(scenario: Scenario, ue_xy_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(M, 2) UAV start: uniform over the area, or on random users (near where the crowd is)."""
    m = scenario.n_uavs
    if rng.random() < 0.5:
        return rng.uniform([0.0, 0.0], [scenario.width_m, scenario.height_m], (m, 2))
    return ue_xy_m[rng.integers(0, len(ue_xy_m), m)].astype(np.float64)


def trained_ranges(args: Any) -> dict[str, list[float]]:
    return {
        "n_uavs": [int(args.fleet_min_uavs), int(args.fleet_max_uavs)],
        "n_ues": [int(args.fleet_min_ues), int(args.fleet_max_ues)],
        "area_side_m": [float(args.fleet_min_area_m), float(args.fleet_max_area_m)],
    }


def network_spec(args: Any, observation: Any) -> Any:
    from uavctl.policy.deepset import DeepSetSpec

    h = int(args.set_hidden)
    return DeepSetSpec.for_observation(
        observation,
        uav_hidden=(h, h),
        gbs_hidden=(max(1, h // 2),),
        head_hidden=tuple(int(x) for x in args.hidden_sizes),
        activation=args.activation,
    )


class _Validation:
    """Greedy rollouts on fixed validation fleets; score = mean ratio to UAVs held at the start."""

    def __init__(self, args: Any, make_spec: Any) -> None:
        from uavctl.train.env import BatchedMovementEnv

        self.cases = []
        for seed in args.validation_seeds:
            sc = random_fleet_scenario(args, VALIDATION_INDEX_BASE + int(seed))
            n_t = min(100, sc.instants)
            traj = sc.ue_trajectory(n_t, int(seed))
            start = random_start(sc, traj[0], np.random.default_rng([int(seed), 0x5EED]))
            env = BatchedMovementEnv(sc, 1, make_spec(sc), start, n_t, reward="rate-change")
            held = self._rollout(env, traj, None)
            self.cases.append((env, traj, held))

    @staticmethod
    def _rollout(env: Any, traj: np.ndarray, act: Any) -> float:
        obs = env.set_trajectories(traj[None])
        total, done = 0.0, False
        while not done:
            a = np.full((1, env.n_uavs), 4) if act is None else act(obs)
            obs, _, sr, done = env.step(a)
            total += float(sr[0])
        return total

    def score(self, act: Any) -> float:
        return float(np.mean([self._rollout(env, tr, act) / held for env, tr, held in self.cases]))


def resumable_checkpoint(path: str | Path, ckpt: Any) -> dict[str, Any]:
    """`ckpt` (loaded from `path`) if this trainer can continue it; else ValueError naming why."""
    from uavctl.train.dqn import CHECKPOINT_FORMAT as PER_UAV_FORMAT

    fmt = ckpt.get("format") if isinstance(ckpt, dict) else None
    if fmt == CHECKPOINT_FORMAT:
        return ckpt
    if fmt in OLD_CHECKPOINT_FORMATS:
        raise ValueError(
            f"--resume {path}: a deep-set checkpoint of format {fmt!r}, written before the "
            "deep-set trainer could resume: it holds no optimizer, target network, replay memory "
            f"or random-generator state, so it cannot continue (format {CHECKPOINT_FORMAT!r} "
            f"can); it still exports (uavctl export {path})"
        )
    if fmt == PER_UAV_FORMAT:
        raise ValueError(
            f"--resume {path}: a per-UAV DQN checkpoint ({fmt!r}), not one of the deep-set "
            "trainer (preset dqn-fleet)"
        )
    raise ValueError(f"--resume {path}: not a uavctl training checkpoint (format {fmt!r})")


def train_fleet(args: Any, checkpoint_in: dict[str, Any] | None = None) -> Any:
    """The `network = deep-set` branch of `uavctl.train.dqn.train`; with `args.resume`, the
    continuation of that checkpoint (`checkpoint_in`, when the caller has loaded it already).

    A resume continues bit for bit: the checkpoint holds the learner (nets, target net, Adam,
    replay memory, sampling generator), the numpy generator of the episode draws, every counter
    and the scalars written so far (`scalars_bytes`). The checks that end a run (the last
    validation, which may pick new best weights) are in the checkpoint for the export, and a
    resume starts from the state before them, as if the run had not stopped."""
    import torch
    from tqdm import tqdm

    from uavctl.plotting import plot_training_curve
    from uavctl.policy.deepset import torch_module
    from uavctl.train.dqn import (
        STOPPED_ON_EPISODES,
        STOPPED_ON_WALL,
        TrainResult,
        cut_scalars,
        epsilon_at,
        observation_spec_from_args,
        read_scalars,
        resolve_device,
        resumed_args,
        wall_budget_spent,
    )
    from uavctl.train.env import BatchedMovementEnv, training_walk_seed
    from uavctl.train.td import TDLearner

    if args.resume:
        if checkpoint_in is None:
            checkpoint_in = torch.load(args.resume, map_location="cpu", weights_only=True)
        checkpoint_in = resumable_checkpoint(args.resume, checkpoint_in)
        args = resumed_args(args, checkpoint_in, "deep-set")
    if args.n_step != 1:
        raise ValueError(f"n_step = {args.n_step}: the deep-set trainer uses 1-step returns")
    if args.encoding != "ego-set":
        raise ValueError(f"encoding {args.encoding!r}: the deep-set network needs `ego-set`")
    if args.encoding_version != 1:
        # v2's move gains are for an action filter (`uavctl bundle guard`); the network skips them
        raise ValueError(
            f"encoding_version = {args.encoding_version}: the deep-set trainer trains on "
            "`ego-set` v1 (guard the exported bundle for v2's move gains)"
        )
    torch.set_num_threads(max(1, args.torch_threads))
    device = resolve_device(args.device)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng([args.seed, 0xF1EE])

    def make_spec(sc: Scenario) -> Any:
        return observation_spec_from_args(args, sc)

    probe = random_fleet_scenario(args, 0)
    net_spec = network_spec(args, make_spec(probe))
    learner = TDLearner(
        args, 1, net_spec.obs_dim, 5, device, make_net=lambda: torch_module(net_spec)
    )
    q_net = learner.q_net

    csv_path: Path
    if checkpoint_in is not None:
        run_dir = Path(args.resume).parent
        csv_path = run_dir / "scalars.csv"
        # the rows written after the checkpoint's state (the end-of-run validation, or a
        # crashed run's last batches) are written again by the continuation: cut them off
        cut_scalars(csv_path, int(checkpoint_in["scalars_bytes"]), args.resume)
        csv_file = csv_path.open("a", newline="")
        writer = csv.writer(csv_file)
    else:
        name = args.run_name or (
            f"fleet__{args.preset}__{args.seed}__{time.strftime('%Y%m%d-%H%M%S')}"
        )
        run_dir = Path(args.out_dir) / name
        if run_dir.exists() and any(run_dir.iterdir()):
            raise ValueError(f"{run_dir}: exists and is not empty (never mixes two runs)")
        run_dir.mkdir(parents=True, exist_ok=True)
        csv_path = run_dir / "scalars.csv"
        csv_file = csv_path.open("w", newline="")
        writer = csv.writer(csv_file)
        writer.writerow(["episode", "global_step", "wall_s", "name", "value"])
    (run_dir / "args.json").write_text(json.dumps(asdict(args), indent=2) + "\n")
    validation = _Validation(args, make_spec) if args.validation_seeds else None

    def greedy_act(obs: np.ndarray) -> np.ndarray:
        e, m, d = obs.shape
        x = torch.as_tensor(obs.reshape(1, e * m, d), device=device)
        return learner.greedy(x).cpu().numpy().reshape(e, m)

    episode, global_step, agent_steps, batch_index = 0, 0, 0, 0
    best_state: dict[str, Any] | None = None
    best_val, best_episode, last_val = -math.inf, -1, float("nan")
    pending, loss_sum, loss_n = 0, 0.0, 0
    next_eval = args.eval_every_episodes
    next_ckpt = args.checkpoint_every_episodes
    wall_before = 0.0
    if checkpoint_in is not None:
        learner.load_state_dict(checkpoint_in)
        rng.bit_generator.state = json.loads(checkpoint_in["numpy_rng_json"])
        loop = checkpoint_in["loop"]  # the counters before the end-of-run checks
        episode, global_step = int(loop["episode"]), int(loop["global_step"])
        agent_steps, batch_index = int(loop["agent_steps"]), int(loop["batch_index"])
        pending = int(loop["pending_transitions"])
        next_eval, next_ckpt = int(loop["next_eval_episode"]), int(loop["next_checkpoint_episode"])
        best_episode, best_val = int(loop["best_episode"]), float(loop["best_val_ratio_to_held"])
        last_val = float(loop["last_val_ratio_to_held"])
        best_state = checkpoint_in.get("loop_best_q_net")
        wall_before = float(checkpoint_in["wall_s"])
    t0 = time.perf_counter()

    def elapsed() -> float:
        return wall_before + time.perf_counter() - t0

    def log(key: str, value: float) -> None:
        writer.writerow([episode, global_step, f"{elapsed():.3f}", key, f"{value:.6g}"])

    def loop_state() -> tuple[dict[str, Any], dict[str, Any] | None, int]:
        """What a resume continues from: counters, the best weights so far, the CSV length."""
        csv_file.flush()
        counters = {
            "episode": episode,
            "global_step": global_step,
            "agent_steps": agent_steps,
            "batch_index": batch_index,
            "pending_transitions": pending,
            "next_eval_episode": next_eval,
            "next_checkpoint_episode": next_ckpt,
            "best_episode": best_episode,
            "best_val_ratio_to_held": best_val,
            "last_val_ratio_to_held": last_val,
        }
        return counters, best_state, csv_path.stat().st_size

    def save_checkpoint(
        complete: bool,
        loop: tuple[dict[str, Any], dict[str, Any] | None, int],
        stopped_on: str | None = None,
    ) -> Path:
        path = run_dir / "checkpoint.pt"
        tmp = path.with_suffix(".pt.tmp")
        counters, loop_best, scalars_bytes = loop
        torch.save(
            {
                "format": CHECKPOINT_FORMAT,
                "complete": complete,
                "stopped_on": stopped_on,  # why the run ended (None: written while it runs)
                "args_json": json.dumps(asdict(args)),
                "network_json": json.dumps(net_spec.to_json()),
                "trained_ranges_json": json.dumps(trained_ranges(args)),
                # q_net, target_net, optimizer, replay, torch_generator, update_step
                **learner.state_dict(),
                "numpy_rng_json": json.dumps(rng.bit_generator.state),
                # what the export takes: the best weights after every check of the run
                **({"best_q_net": best_state} if best_state is not None else {}),
                "best_episode": best_episode,
                "best_val_ratio_to_held": best_val,
                "episode": episode,
                "global_step": global_step,
                "agent_steps": agent_steps,
                "wall_s": elapsed(),
                # what a resume takes: the state before the end-of-run checks
                "loop": counters,
                **({"loop_best_q_net": loop_best} if loop_best is not None else {}),
                "scalars_bytes": scalars_bytes,
            },
            tmp,
        )
        tmp.replace(path)
        return path

    bar = tqdm(
        total=args.episodes,
        initial=min(episode, args.episodes),
        disable=not args.progress,
        unit="ep",
        dynamic_ncols=True,
    )
    while episode < args.episodes and not wall_budget_spent(args.max_wall_s, elapsed()):
        sc = random_fleet_scenario(args, TRAIN_INDEX_BASE + args.seed * 1_000_003 + batch_index)
        batch_index += 1
        m = sc.n_uavs
        n_env = max(1, min(args.n_envs, args.fleet_links_per_batch // (sc.n_ues * m)))
        n_t = sc.instants
        window = min(args.fleet_window_instants, n_t - 1)
        start_t = int(rng.integers(0, n_t - window))
        seeds = [training_walk_seed(args.seed, episode + e) for e in range(n_env)]
        traj = np.stack([sc.ue_trajectory(n_t, s) for s in seeds])
        start_xy = random_start(sc, traj[0, start_t], rng)
        env = BatchedMovementEnv(sc, n_env, make_spec(sc), start_xy, n_t, reward=args.reward)
        env.set_trajectories(traj)
        obs = env.seek(start_t)
        eps = epsilon_at(args, episode)
        rates = np.zeros(n_env)
        for _ in range(window):
            greedy = greedy_act(obs)
            explore = rng.random(greedy.shape) < eps
            actions = np.where(explore, rng.integers(0, 5, greedy.shape), greedy)
            next_obs, rewards, sum_rate_bps, done = env.step(actions)
            rewards = fleet_scaled(rewards, m)  # on the paper fleet's scale
            rates += sum_rate_bps
            d = obs.shape[-1]
            learner.memory.add(
                obs.reshape(1, -1, d),
                actions.reshape(1, -1),
                rewards.reshape(1, -1),
                next_obs.reshape(1, -1, d),
            )
            obs = next_obs
            global_step += 1
            agent_steps += n_env * m
            pending += n_env * m
            if learner.memory.size[0] < max(args.learning_starts, args.batch_size):
                pending = 0
                continue
            while pending >= args.transitions_per_update:
                pending -= args.transitions_per_update
                learner.update()
                loss_sum += learner.last_loss
                loss_n += 1
            if done:
                break
        episode += n_env
        log("charts/episode_sum_rate_bps", float(rates.mean() / window))
        log("charts/fleet_uavs", m)
        log("charts/fleet_ues", sc.n_ues)
        log("charts/epsilon", eps)
        if loss_n:
            log("losses/td_loss", loss_sum / loss_n)
            loss_sum, loss_n = 0.0, 0
        log("charts/agent_steps_per_s", agent_steps / max(elapsed(), 1e-9))
        if validation is not None and episode >= next_eval:
            next_eval = episode + args.eval_every_episodes
            last_val = validation.score(greedy_act)
            log("charts/val_ratio_to_held", last_val)
            if last_val > best_val:
                best_val, best_episode = last_val, episode
                best_state = {k: v.detach().cpu().clone() for k, v in q_net.state_dict().items()}
        if episode >= next_ckpt:
            next_ckpt = episode + args.checkpoint_every_episodes
            save_checkpoint(False, loop_state())
        csv_file.flush()
        bar.update(n_env)
        bar.set_postfix(uavs=m, ues=sc.n_ues, val=f"{last_val:.3f}", eps=f"{eps:.2f}")
    bar.close()
    loop_end = loop_state()  # a resume continues from here, not after the checks below
    stopped_on = STOPPED_ON_EPISODES if episode >= args.episodes else STOPPED_ON_WALL
    if stopped_on == STOPPED_ON_WALL:  # after loop_end: a resume cuts this row off again
        log("run/stopped_on_max_wall_s", args.max_wall_s)
    if validation is not None:
        last_val = validation.score(greedy_act)
        log("charts/val_ratio_to_held", last_val)
        if last_val > best_val:
            best_val, best_episode = last_val, episode
            best_state = {k: v.detach().cpu().clone() for k, v in q_net.state_dict().items()}
    checkpoint = save_checkpoint(True, loop_end, stopped_on)
    csv_file.close()
    with contextlib.suppress(KeyError, ValueError):  # the CSV is there in any case
        plot_training_curve(
            read_scalars(run_dir / "scalars.csv"), run_dir / "training_curve.png", "random fleets"
        )
    print(
        f"deep set: best validation ratio to held UAVs {best_val:.4f} (episode {best_episode}), "
        f"{agent_steps} UAV transitions, {learner.update_step} gradient steps"
    )
    # the validation score is a ratio, not a sum rate: no Mbit/s figure to report here
    return TrainResult(
        run_dir, checkpoint, float("nan"), episode, elapsed(), agent_steps, stopped_on
    )


def export_fleet_checkpoint(
    ckpt: dict[str, Any],
    checkpoint: str | Path,
    out_dir: str | Path,
    export_command: list[str] | None = None,
    which: str = "best",
    scenario_path: str = "scenarios/paper.toml",
) -> Path:
    """A fleet checkpoint → bundle. The bundle's `scenario` is the one `uavctl bundle measure`
    measures it on (default paper.toml); its observation spec is bound to that scenario, the
    policy itself flies any scenario inside `trained_ranges`."""
    from uavctl.policy.bundle import TRAINING_SCALARS_FILE, save_bundle
    from uavctl.policy.deepset import DeepSetSpec, torch_module
    from uavctl.scenario import load_scenario
    from uavctl.train.dqn import args_from_json, observation_spec_from_args
    from uavctl.train.export import package_versions

    if not ckpt.get("complete", False):
        print(f"warning: {checkpoint} is from a run that did not finish (exporting its state)")
    args_dict = json.loads(ckpt["args_json"])
    args = args_from_json(args_dict)
    net_spec = DeepSetSpec.from_json(json.loads(ckpt["network_json"]))
    scenario = load_scenario(scenario_path)
    obs = observation_spec_from_args(args, scenario)
    state = ckpt["best_q_net"] if which == "best" and "best_q_net" in ckpt else ckpt["q_net"]
    module = torch_module(net_spec)
    module.load_state_dict(state)
    selected = (
        {
            "weights": "best on validation",
            "episode": int(ckpt["best_episode"]),
            "validation_fleets": [VALIDATION_INDEX_BASE + int(s) for s in args.validation_seeds],
            "val_ratio_to_held": float(ckpt["best_val_ratio_to_held"]),
        }
        if which == "best" and "best_q_net" in ckpt
        else {"weights": "last", "episode": int(ckpt["episode"])}
    )
    meta: dict[str, Any] = {
        "preset": args.preset,
        "step_m": float(scenario.uav_step_m),
        "fleet_agnostic": True,
        "trained_ranges": json.loads(ckpt["trained_ranges_json"]),
        "scenario": {
            "name": scenario.name,
            "content_hash": scenario.content_hash,
            "path": scenario_path,
        },
        "training": args_dict,
        "training_progress": {
            "complete": bool(ckpt.get("complete", False)),
            # episodes | max_wall_s (None: a checkpoint from before the end, or an older one)
            "stopped_on": ckpt.get("stopped_on"),
            "episodes": int(ckpt["episode"]),
            "agent_steps": int(ckpt["agent_steps"]),
            "gradient_steps": int(ckpt["update_step"]),
            "wall_s": float(ckpt["wall_s"]),
            "exported": selected,
        },
        "results": {},
        "command": args_dict.get("command") or [],
        "export_command": export_command or [],
        "packages": package_versions(),
    }
    scalars_csv = Path(checkpoint).parent / "scalars.csv"
    extra = {TRAINING_SCALARS_FILE: scalars_csv.read_bytes()} if scalars_csv.exists() else None
    return save_bundle(out_dir, net_spec, obs, module.numpy_weights(), meta, extra_files=extra)
