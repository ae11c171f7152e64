"""DQN for UAV movement (the paper's Algorithm 1), CleanRL style: read it top to bottom.

One DQN per UAV (stacked into one batched module), experience replay with uniform sampling, a
target network copied every C gradient steps, ε-greedy exploration. E episodes are stepped
together by `BatchedMovementEnv` (arrays, not a loop over environments); after every batched
instant each agent's DQN takes `updates_per_instant` gradient steps.

    uavctl train --preset paper --seed 1 --episodes 400
    uavctl train --resume runs/<run>/checkpoint.pt          # continue where it stopped

Every setting is a field of `Args` below; tyro turns each into a flag (`--n-envs`,
`--double-dqn/--no-double-dqn`, …) whose `--help` text is the field's docstring with its default.
A preset only changes defaults, any flag given on the command line wins. Outputs in
`runs/<run_name>/`: `scalars.csv` (charts/…, losses/…), `training_curve.png` (sum rate vs
episode, the paper's Fig. 4), `checkpoint.pt` (torch, loadable with `weights_only=True`),
`args.json`.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tyro

from uavctl.plotting import plot_training_curve

# the preset names, as a type: tyro offers them as the choices of `--preset` (a test checks that
# they are exactly PRESETS' keys)
PresetName = Literal["paper", "dqn-grid", "dqn-fleet"]
# the per-UAV trainer's checkpoints (`uavctl.train.fleet` writes its own)
CHECKPOINT_FORMAT = "uavctl-dqn-checkpoint-1"

PRESETS: dict[str, dict[str, Any]] = {
    # the paper, Section VI: (α, γ, N, B, C) = (0.01, 0.9, 2000, 50, 200), MLP 2-10-5, ε = 0.1
    "paper": {},
    # sees the users and the other UAVs; double DQN, Huber loss, a larger net, decaying ε,
    # exported weights chosen on validation walks 101–103 (never the evaluation seeds 1–3)
    "dqn-grid": {
        "encoding": "grid",
        "encoding_version": 2,  # v2 adds the egocentric UE patch (+10 % validation sum rate)
        "grid_cells": 8,
        "hidden_sizes": (64, 64),
        "buffer_size": 50_000,
        "batch_size": 128,
        "target_update_steps": 500,
        "learning_rate": 1e-3,
        "epsilon_start": 0.5,
        "epsilon_end": 0.02,
        "epsilon_decay_episodes": 96,
        "double_dqn": True,
        "loss": "huber",
        "updates_per_instant": 2,
        "validation_seeds": (101, 102, 103),
    },
    # one deep set shared by every UAV over `ego-set` observations (metres, any fleet/area),
    # trained on randomised fleets, UE counts, areas, GBS layouts and crowd motions
    # (`uavctl.train.fleet`); exported weights chosen on validation fleets 101–103
    "dqn-fleet": {
        "network": "deep-set",
        "encoding": "ego-set",
        "encoding_version": 1,
        "patch_cells": 5,
        "coarse_cell_m": 1600.0,
        "hidden_sizes": (128, 128),
        "buffer_size": 100_000,
        "batch_size": 256,
        "target_update_steps": 500,
        "learning_rate": 5e-4,
        "epsilon_start": 0.5,
        "epsilon_end": 0.05,
        "epsilon_decay_episodes": 150,
        "double_dqn": True,
        "loss": "huber",
        "reward": "rate-change",
        "learning_starts": 2000,
        "episodes": 100_000,
        "n_envs": 8,
        "eval_every_episodes": 40,
        "checkpoint_every_episodes": 40,
        "validation_seeds": (101, 102, 103),
        "max_wall_s": 1800.0,
    },
}


@dataclass
class Args:
    """Every training setting (`uavctl train --help` shows each docstring with its default)."""

    preset: PresetName = "paper"
    """settings preset: `paper` (the paper's DQN), `dqn-grid` (observation with users and UAVs)
    or `dqn-fleet` (one deep set for any fleet and area, trained on random fleets)"""
    scenario: str = "paper"
    """scenario to train on: a shipped name (`uavctl scenarios`) or a file"""
    seed: int = 1
    """seed of the network init, exploration, replay sampling and training walks"""
    episodes: int = 256
    """training episodes, a multiple of n_envs (the paper trains 50 000)"""
    n_envs: int = 8
    """episodes stepped together as arrays (the batched training path)"""
    instants: int = 0
    """instants per episode (0: the scenario's T)"""
    encoding: str = "xy"
    """observation encoding (`uavctl.policy.observation`): `xy` (paper), `grid` or `ego`; the
    encoder takes the parameters it declares from the fields below"""
    encoding_version: int = 1
    """version of the observation encoding"""
    grid_cells: int = 8
    """G of the `grid` encoding's G×G UE-count grid"""
    patch_cells: int = 7
    """P of the `grid` v2 encoding's egocentric P×P UE-count patch"""
    patch_cell_m: float = 250.0
    """cell side (m) of the `grid` v2 / `ego` fine patch"""
    coarse_cells: int = 5
    """Q of the `ego` encoding's coarse egocentric Q×Q UE-count patch"""
    coarse_cell_m: float = 1000.0
    """cell side (m) of the `ego` / `ego-set` coarse patch"""
    motion_lag_instants: int = 5
    """`ego` v2: the UEs' velocity is their displacement over this many instants"""
    forecast_instants: float = 10.0
    """`ego` v2: its forecast patches show the UEs this many instants ahead"""
    probe_near_steps: int = 4
    """`ego` v4: the near long probes move this many steps in each direction"""
    probe_far_steps: int = 10
    """`ego` v4: the far long probes (now and on the forecast) move this many steps"""
    probe_forecast_instants: float = 10.0
    """`ego` v4: its forecast probes see the UEs this many instants ahead"""
    fine_cell_m: float = 100.0
    """cell side (m) of the `ego-set` fine density patch"""
    mid_cell_m: float = 400.0
    """cell side (m) of the `ego-set` middle density patch"""
    base_cell_m: float = 50.0
    """grid (m) of the `ego-set` summed-area table (patch corners snap to it)"""
    density_ref_share_per_km2: float = 0.01
    """`ego-set` density unit: share of all UEs per km² that reads log(2)"""
    edge_cap_m: float = 2000.0
    """`ego-set`: area-edge distances beyond this (m) read as this"""
    n_neighbours: int = 8
    """`ego-set`: slots for the nearest other UAVs"""
    n_gbs: int = 4
    """`ego-set`: slots for the nearest ground stations"""
    neighbour_range_m: float = 20000.0
    """`ego-set`: UAVs and GBSs farther than this (m) leave their slot empty"""
    network: str = "per-agent-mlp"
    """Q-network: `per-agent-mlp` (one MLP per UAV, the paper) or `deep-set` (one network shared
    by every UAV over `ego-set` observations, trained on random fleets: `uavctl.train.fleet`)"""
    set_hidden: int = 64
    """deep set: width of the per-neighbour MLP (two layers; the GBS MLP has one of half)"""
    fleet_min_uavs: int = 2
    """deep set: fewest UAVs of a random training fleet"""
    fleet_max_uavs: int = 64
    """deep set: most UAVs of a random training fleet"""
    fleet_min_ues: int = 200
    """deep set: fewest UEs of a random training scenario"""
    fleet_max_ues: int = 20000
    """deep set: most UEs of a random training scenario"""
    fleet_min_area_m: float = 2000.0
    """deep set: shortest area side (m) of a random training scenario"""
    fleet_max_area_m: float = 16000.0
    """deep set: longest area side (m) of a random training scenario"""
    fleet_instants: int = 200
    """deep set: horizon T of the random training scenarios (crowd schedules span it)"""
    fleet_window_instants: int = 50
    """deep set: instants flown per training episode, from a random start inside T"""
    fleet_links_per_batch: int = 200_000
    """deep set: episodes stepped together = max(1, min(n_envs, this // (UEs · UAVs)))"""
    transitions_per_update: int = 16
    """deep set: one gradient step per this many new transitions (all UAVs share one memory)"""
    max_wall_s: float = 0.0
    """stop training at the end of the episode batch that reaches this wall time (s; 0: no
    limit): the run's total, a resume counts the time before it and may only raise it"""
    hidden_sizes: tuple[int, ...] = (10,)
    """hidden layer widths of each UAV's MLP (paper: one layer of 10)"""
    activation: str = "relu"
    """hidden activation: relu or tanh"""
    share_weights: bool = False
    """per-UAV MLP: one set of weights trained on every UAV's transitions (parameter sharing;
    the observation must then be egocentric, e.g. `ego`); the bundle stores a copy per UAV"""
    buffer_size: int = 2000
    """replay memory N per UAV (paper: 2000)"""
    batch_size: int = 50
    """mini-batch B per UAV and gradient step (paper: 50)"""
    target_update_steps: int = 200
    """copy the online net into the target net every C gradient steps (paper: 200)"""
    learning_rate: float = 0.01
    """Adam learning rate α (paper: 0.01)"""
    gamma: float = 0.9
    """discount factor γ (paper: 0.9)"""
    epsilon_start: float = 0.1
    """ε at the first episode (paper: 0.1, i.e. 90 % greedy / 10 % random)"""
    epsilon_end: float = 0.1
    """ε after `epsilon_decay_episodes` (paper: 0.1, constant)"""
    epsilon_decay_episodes: int = 0
    """episodes over which ε falls linearly from start to end (0: constant ε_start)"""
    double_dqn: bool = False
    """double DQN target: the online net picks a', the target net values it"""
    loss: str = "mse"
    """TD loss: mse (paper) or huber"""
    reward: str = "paper"
    """per-agent reward of its own move: `paper` (+1 / −0.2 / −1 by the sign of the sum-rate
    change) or `rate-change` (100 × the relative change, clipped to ±10: its size, not its sign)"""
    train_variants: int = 0
    """train on this many crowd-motion variants of the train split (`uavctl.variants`, indices
    0..K−1) besides the scenario's own walks (0: the scenario only). Never the held-out split"""
    variant_share: float = 0.5
    """share of training episodes that fly a variant (with `train_variants` > 0)"""
    validation_variants: int = 0
    """also validate on this many train-split variants that training never flies (indices
    `train_variants`.., walk = the first validation seed); never the held-out split"""
    demo_walks: int = 0
    """route-oracle demonstrations (DQfD): this many of the scenario's own training walks, solved
    by `route-oracle` in hindsight (`uavctl.train.demos`; cached, solve ahead with
    `python -m uavctl.train.demos`). 0 with `demo_variants` 0: no demonstrations"""
    demo_variants: int = 0
    """also demonstrations on one walk of each of the first K train-split variants (K ≤
    `train_variants` when validating on variants, so the validation variants stay unseen)"""
    demo_passes: int = 1
    """passes of the route oracle over the UAVs for the demonstrations"""
    demo_teacher: str = "route-oracle"
    """who demonstrates: `route-oracle` (hindsight routes) or a causal planner spec flown on
    the demonstration walks (e.g. `predictive`: what a policy could learn from the present)"""
    demo_pretrain_steps: int = 0
    """gradient steps on the demonstrations alone before the first episode (TD + margin)"""
    demo_margin: float = 0.8
    """DQfD large margin ℓ: the demonstrated action must beat every other by ℓ in Q"""
    demo_margin_weight: float = 1.0
    """weight λ of the margin loss on demonstration samples"""
    demo_batch_share: float = 0.25
    """share of every mini-batch drawn from the demonstrations during the episodes (0: only in
    pretraining)"""
    shaping_scale: float = 0.0
    """κ of reward shaping from the route oracle's value to go on the demonstration walks
    (`uavctl.train.demos.oracle_potential`): Φ = κ · (the oracle's hindsight value of being at
    a cell − at its own cell), in instants of the fleet's rate; a move earns Φ(after) −
    Φ(before) on top of its reward. 0: off. Only training rewards change; the policy still sees
    only the present"""
    shaping_share: float = 0.5
    """share of training episodes that fly a demonstration walk with shaping"""
    anchor_weight: float = 0.0
    """fine-tuning (`init_bundle`, `run --learn`, `--from-runs`): weight β of an anchor loss
    β·mean_a (Q(s, a) − Q_parent(s, a))² on every replayed sample: the starting weights' values
    hold on the new data except where its TD targets disagree, which bounds how far the shared
    weights move (a few flown transitions otherwise overwrite what training over many crowds
    taught; docs/learning.md). 0: off"""
    max_loss_pct: float = 0.0
    """train within the `gain-margin` action filter the bundle will act with
    (`uavctl.policy.action_filter`, `ego` v3 only): the greedy move, in the rollouts, the
    validation and the TD target's max, is taken among the moves whose immediate gain is within
    this many points of the best move's; the exported bundle carries the filter. 0: off"""
    reach_fraction_min: float = 1.0
    """vehicles that lag their setpoints: in each training episode the UAVs cover a share f of
    every hop, f drawn per episode uniformly in [this, 1] (a flown vehicle ends most hops a few
    metres short; `evaluate --reach-fraction` scores the same model). Validation keeps f = 1.
    1: they arrive"""
    init_bundle: str = ""
    """start from this policy bundle's weights (a shipped name or a folder) instead of a random
    init: fine-tuning; its network and observation encoding must be the run's own"""
    n_step: int = 1
    """n-step returns: target Σ γ^i r_(t+i), i < n, + γ^n max Q(s_(t+n)) (paper: 1)"""
    updates_per_instant: int = 1
    """gradient steps per batched instant (each agent, each step one mini-batch)"""
    learning_starts: int = 200
    """transitions per UAV in the replay memory before learning starts"""
    max_grad_norm: float = 10.0
    """gradient norm clip per step (0: off)"""
    eval_every_episodes: int = 32
    """greedy evaluation on the scenario's evaluation walk every this many episodes (0: off)"""
    eval_instants: int = 0
    """instants of the periodic evaluation (0: the episode length)"""
    validation_seeds: tuple[int, ...] = ()
    """walk seeds of the periodic greedy validation; the best-scoring weights are kept in the
    checkpoint (`best_q_net`) and exported (empty: no validation, the last weights are exported).
    Keep them apart from the evaluation seeds that are reported (1, 2, 3)"""
    checkpoint_every_episodes: int = 32
    """write checkpoint.pt every this many episodes (and at the end)"""
    device: str = "auto"
    """torch device: auto (cuda if available), cpu or cuda"""
    torch_threads: int = 1
    """torch CPU threads (small nets: 1 is fastest and fair on shared machines)"""
    out_dir: str = "runs"
    """parent directory of the run directory"""
    run_name: str = ""
    """run directory name (empty: {scenario}__{preset}__{seed}__{time})"""
    progress: bool = True
    """show a progress bar"""
    resume: str = ""
    """checkpoint.pt to continue from, bit for bit (its settings are used; `episodes` may be
    raised, and `max_wall_s`, the run's total training time; a `preset` must be the
    checkpoint's, any other setting is refused)"""
    # recorded, not settings: no flag (tyro.conf.Suppress)
    command: Annotated[list[str], tyro.conf.Suppress] = field(default_factory=list)
    """the command line that started this run (recorded, not a setting)"""
    resume_commands: Annotated[list[list[str]], tyro.conf.Suppress] = field(default_factory=list)
    """the command lines that continued this run with `--resume` (recorded, not a setting)"""


def make_args(preset: str = "paper", **overrides: Any) -> Args:
    """Args with a preset's defaults and explicit overrides (the API for online learning)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; known: {', '.join(PRESETS)}")
    values = {**PRESETS[preset], **overrides, "preset": preset}
    args = Args(**values)
    args.hidden_sizes = tuple(int(h) for h in args.hidden_sizes)
    args.validation_seeds = tuple(int(v) for v in args.validation_seeds)
    return args


def args_from_json(data: dict[str, Any]) -> Args:
    names = {f.name for f in dataclasses.fields(Args)}
    args = Args(**{k: v for k, v in data.items() if k in names})
    args.hidden_sizes = tuple(int(h) for h in args.hidden_sizes)
    args.validation_seeds = tuple(int(v) for v in args.validation_seeds)
    return args


# --- resume: what the resuming command may change, and the scalars it continues ---------------

# what a resume may change, by trainer (the rest are the checkpoint's settings)
RESUME_FIELDS = {"per-uav": ("episodes", "max_wall_s"), "deep-set": ("episodes", "max_wall_s")}
# why a run's training loop ended (recorded as `stopped_on` in its checkpoint and bundle)
STOPPED_ON_EPISODES = "episodes"  # the episode target
STOPPED_ON_WALL = "max_wall_s"  # the wall-time budget, before the target


def wall_budget_spent(max_wall_s: float, elapsed_s: float) -> bool:
    """The run's wall-time budget is used up (0: no budget)."""
    return bool(max_wall_s) and elapsed_s >= max_wall_s


# given with `--resume` and taken as they are: not settings of the run
_RESUME_ALWAYS = ("resume", "progress", "command", "resume_commands")


def _trainer_of_preset(preset: str) -> str:
    return "deep-set" if PRESETS[preset].get("network") == "deep-set" else "per-uav"


def resume_given(args: Args) -> set[str]:
    """The fields a resuming `args` gives: the flags of its `uavctl train` command line
    (`args.command`), or, for a call without one, the fields that differ from its preset's
    defaults (all a call can say; `preset` itself when it is not the default)."""
    if args.command[:2] == ["uavctl", "train"]:
        return given_fields(args.command[2:])
    # a call from code with a command of its own (e.g. `uavctl sweep NAME ID`) says nothing
    # by flags: what differs from the preset is what it gives
    base = make_args(args.preset)
    given = {
        f.name for f in dataclasses.fields(Args) if getattr(args, f.name) != getattr(base, f.name)
    }
    return given | ({"preset"} if args.preset != Args().preset else set())


def resumed_args(args: Args, checkpoint: dict[str, Any], trainer: str) -> Args:
    """The settings a resume runs with: the checkpoint's, with exactly what the resuming command
    gives of `RESUME_FIELDS[trainer]` (`episodes` and `max_wall_s` only upwards; a lower
    `max_wall_s` is refused, 0 being no limit). A `--preset` other than the
    checkpoint's, or any other setting, is refused (ValueError naming it and the checkpoint):
    neither would be used, and a preset's defaults never apply to a resumed run."""
    saved = args_from_json(json.loads(checkpoint["args_json"]))
    given = resume_given(args)
    kind = {"per-uav": "a per-UAV DQN checkpoint", "deep-set": "a deep-set checkpoint"}[trainer]
    if "preset" in given and args.preset != saved.preset:
        other = _trainer_of_preset(args.preset)
        which = "the per-UAV DQN trainer" if other == "per-uav" else "the deep-set trainer"
        raise ValueError(
            f"--preset {args.preset} (a preset of {which}) with --resume {args.resume}: that is "
            f"{kind}, trained with --preset {saved.preset}; a resume continues with the "
            "checkpoint's settings: leave --preset out"
        )
    allowed = RESUME_FIELDS[trainer]
    refused = sorted(given - {*allowed, *_RESUME_ALWAYS, "preset"})
    if refused:
        flags = ", ".join("--" + n.replace("_", "-") for n in refused)
        may = ", ".join("--" + n.replace("_", "-") for n in allowed)
        raise ValueError(
            f"{flags} with --resume {args.resume}: a resume continues with the checkpoint's "
            f"settings ({kind}); only {may} may be given"
        )
    if "episodes" in given:
        saved.episodes = max(saved.episodes, args.episodes)
    if "max_wall_s" in given:
        # the budget is the run's total across resumes: a lower one would end the run at a
        # time it has already been told it may pass (0 = no limit, above every budget)
        lower = (args.max_wall_s != 0) and (
            saved.max_wall_s == 0 or args.max_wall_s < saved.max_wall_s
        )
        if lower:
            limit = "0 (no limit)" if saved.max_wall_s == 0 else f"{saved.max_wall_s:.10g}"
            raise ValueError(
                f"--max-wall-s {args.max_wall_s:.10g} with --resume {args.resume}: lower than the "
                f"checkpoint's --max-wall-s {limit}; a resume may only raise the run's total "
                "wall-time budget (or give 0: no limit)"
            )
        saved.max_wall_s = args.max_wall_s
    saved.resume, saved.progress = args.resume, args.progress
    saved.resume_commands = [*saved.resume_commands, list(args.command)]
    return saved


def cut_scalars(csv_path: Path, n_bytes: int, checkpoint: str | Path) -> None:
    """Cut `csv_path` back to its first `n_bytes`, what `checkpoint` had written: the rows after
    them (a crashed run's batches after its last checkpoint, a finished run's end-of-run
    validation) are written again by the resume. The kept part goes to a temporary file renamed
    over the old one, so a crash here leaves one whole file, never a cut one."""
    if not csv_path.is_file() or csv_path.stat().st_size < n_bytes:
        raise ValueError(
            f"--resume {checkpoint}: {csv_path} is missing or shorter than when the checkpoint "
            f"was written ({n_bytes} bytes): not this run's scalars"
        )
    tmp = csv_path.with_name(csv_path.name + ".tmp")
    with csv_path.open("rb") as src, tmp.open("wb") as dst:
        left = n_bytes
        while left:
            chunk = src.read(min(left, 1 << 20))
            dst.write(chunk)
            left -= len(chunk)
        dst.flush()
        os.fsync(dst.fileno())
    tmp.replace(csv_path)


def scalars_bytes_through(csv_path: Path, episode: int) -> int:
    """For checkpoints written before they recorded `scalars_bytes`: the length of the header
    and the rows up to `episode` (rows come in episode order)."""
    n_bytes = 0
    with csv_path.open("rb") as f:
        for i, line in enumerate(f):
            if i and int(line.split(b",", 1)[0]) > episode:
                break
            n_bytes += len(line)
    return n_bytes


def observation_spec_from_args(args: Args, scenario: Any) -> Any:
    """The encoder named by `args.encoding`/`encoding_version`, with the parameters it declares
    (and only those) taken from `args`."""
    from uavctl.policy.observation import ObservationSpec, encoder_parameter_names

    names = encoder_parameter_names(args.encoding, args.encoding_version)
    params = {name: getattr(args, name) for name in names}
    return ObservationSpec.for_scenario(args.encoding, args.encoding_version, scenario, **params)


def epsilon_at(args: Args, episode: int) -> float:
    if args.epsilon_decay_episodes <= 0:
        return args.epsilon_start
    frac = min(1.0, episode / args.epsilon_decay_episodes)
    return args.epsilon_start + frac * (args.epsilon_end - args.epsilon_start)


# --- the Q-networks ------------------------------------------------------------------------------


def _torch() -> Any:
    import torch

    return torch


def make_agent_mlps(
    n_agents: int,
    obs_dim: int,
    hidden_sizes: tuple[int, ...],
    n_actions: int,
    activation: str,
    shared: bool = False,
) -> Any:
    """One MLP per agent, stacked: forward (A, B, obs_dim) → (A, B, n_actions) via batched matmul.

    Parameters `w{i}` (A, in, out) and `b{i}` (A, out): exactly the bundle's tensors. With
    `shared`, one MLP for every agent: parameters (1, in, out) / (1, out), expanded to A in the
    forward pass (so every agent's loss trains them), and `numpy_weights` a copy per agent.
    """
    torch = _torch()
    nn = torch.nn

    class _AgentMLPs(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            sizes = [obs_dim, *hidden_sizes, n_actions]
            self.activation = activation
            self.n_layers = len(sizes) - 1
            self.shared = shared
            stacks = 1 if shared else n_agents
            for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
                bound = 1.0 / np.sqrt(n_in)  # nn.Linear's default init range
                self.register_parameter(
                    f"w{i}",
                    nn.Parameter(torch.empty(stacks, n_in, n_out).uniform_(-bound, bound)),
                )
                self.register_parameter(
                    f"b{i}", nn.Parameter(torch.empty(stacks, n_out).uniform_(-bound, bound))
                )

        def forward(self, x: Any) -> Any:
            agents = x.shape[0]
            for i in range(self.n_layers):
                w, b = getattr(self, f"w{i}"), getattr(self, f"b{i}")
                if self.shared:
                    w, b = w.expand(agents, -1, -1), b.expand(agents, -1)
                x = torch.baddbmm(b[:, None, :], x, w)
                if i < self.n_layers - 1:
                    x = torch.relu(x) if self.activation == "relu" else torch.tanh(x)
            return x

        def numpy_weights(self) -> list[tuple[np.ndarray, np.ndarray]]:
            out = []
            for i in range(self.n_layers):
                w = getattr(self, f"w{i}").detach().cpu().numpy().astype(np.float32)
                b = getattr(self, f"b{i}").detach().cpu().numpy().astype(np.float32)
                if self.shared:  # the bundle format holds one MLP per agent
                    w, b = np.repeat(w, n_agents, axis=0), np.repeat(b, n_agents, axis=0)
                out.append((w, b))
            return out

        def load_agent_weights(self, weights: list[tuple[np.ndarray, np.ndarray]]) -> None:
            """A bundle's per-agent weights; shared nets need every agent's to be equal."""
            for i, (w, b) in enumerate(weights):
                w, b = np.asarray(w), np.asarray(b)
                if self.shared:
                    if not (np.all(w == w[:1]) and np.all(b == b[:1])):
                        raise ValueError(
                            "share_weights: the bundle's UAVs have different weights (layer "
                            f"{i}); only a bundle trained with shared weights can start a "
                            "shared run"
                        )
                    w, b = w[:1], b[:1]
                with torch.no_grad():
                    getattr(self, f"w{i}").copy_(torch.as_tensor(w))
                    getattr(self, f"b{i}").copy_(torch.as_tensor(b))

    return _AgentMLPs()


# --- training -----------------------------------------------------------------------------------


@dataclass
class TrainResult:
    run_dir: Path
    checkpoint: Path
    final_eval_sum_rate_bps: float
    episodes: int
    wall_s: float
    agent_steps: int
    stopped_on: str = STOPPED_ON_EPISODES
    """why training ended: the episode target (`episodes`) or the wall budget (`max_wall_s`)"""


def resolve_device(name: str) -> Any:
    torch = _torch()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def greedy_eval(
    q_net: Any,
    env: Any,
    trajectories: np.ndarray,
    device: Any,
    gain_margin: tuple[int, float] | None = None,
) -> tuple[float, np.ndarray]:
    """Greedy rollout on fixed UE trajectories (E, T, U, 2), mean channel → (mean bps, (T, E)).
    `gain_margin` (gain start, margin in observation units): greedy among the moves it allows."""
    from uavctl.train.td import masked_argmax

    torch = _torch()
    obs = env.set_trajectories(trajectories)
    rates = []
    with torch.no_grad():
        while True:
            obs_t = torch.as_tensor(obs.transpose(1, 0, 2), device=device)
            actions = masked_argmax(q_net(obs_t), obs_t, gain_margin).cpu().numpy().T
            obs, _, sr, done = env.step(actions)
            rates.append(sr)
            if done:
                break
    arr = np.array(rates)
    return float(arr.mean()), arr


def _refuse_ue_forecast(path: str) -> None:
    """The training env shows the UEs where they are, so a bundle that sees them forecast
    (`ue_forecast`) would be fine-tuned on inputs it never flies on: refused, naming its source."""
    from uavctl.policy.bundle import POLICY_JSON, load_bundle

    bundle = load_bundle(path)
    if bundle.ue_forecast is not None:
        source = (bundle.metadata.get("derived_from") or {}).get("path")
        raise ValueError(
            f"init_bundle {path}/{POLICY_JSON}: field ue_forecast = "
            f"{bundle.ue_forecast.to_json()}: training sees the UEs unforecast; fine-tune the "
            f"bundle it was derived from ({source}) and add the forecast after "
            "(`uavctl bundle forecast`)"
        )


def train(args: Args) -> TrainResult:
    torch = _torch()
    from uavctl.train.fleet import EXPORT_FORMATS as FLEET_FORMATS
    from uavctl.train.fleet import train_fleet

    checkpoint_in: dict[str, Any] | None = None
    if args.resume:
        # the checkpoint, not the resuming command's preset, says which trainer continues it
        checkpoint_in = torch.load(args.resume, map_location="cpu", weights_only=True)
        fmt = checkpoint_in.get("format") if isinstance(checkpoint_in, dict) else None
        if fmt in FLEET_FORMATS:
            return train_fleet(args, checkpoint_in)
        if fmt != CHECKPOINT_FORMAT:
            raise ValueError(f"--resume {args.resume}: not a uavctl training checkpoint ({fmt!r})")
    elif args.network == "deep-set":  # one shared network over random fleets
        return train_fleet(args)
    from tqdm import tqdm

    from uavctl.scenario import load_scenario
    from uavctl.train.env import BatchedMovementEnv, training_walk_seed
    from uavctl.train.reference import initial_positions
    from uavctl.train.td import NStepWindow, TDLearner

    if checkpoint_in is not None:
        args = resumed_args(args, checkpoint_in, "per-uav")

    torch.set_num_threads(max(1, args.torch_threads))
    device = resolve_device(args.device)
    scenario = load_scenario(args.scenario)
    instants = args.instants or scenario.instants
    obs_spec = observation_spec_from_args(args, scenario)
    initial = initial_positions(scenario)
    m = scenario.n_uavs
    n_actions = 5
    env = BatchedMovementEnv(scenario, args.n_envs, obs_spec, initial, instants, reward=args.reward)

    csv_path: Path
    if checkpoint_in is not None:
        run_dir = Path(args.resume).parent
        csv_path = run_dir / "scalars.csv"
        if "scalars_bytes" in checkpoint_in:
            scalars_bytes = int(checkpoint_in["scalars_bytes"])
        elif csv_path.is_file():  # an older checkpoint: its episodes' rows
            scalars_bytes = scalars_bytes_through(csv_path, int(checkpoint_in["episode"]))
        else:
            scalars_bytes = 0  # cut_scalars refuses it, naming the file
        # the rows after the checkpoint are written again below: cut them off first
        cut_scalars(csv_path, scalars_bytes, args.resume)
    else:
        name = args.run_name or (
            f"{scenario.name}__{args.preset}__{args.seed}__{time.strftime('%Y%m%d-%H%M%S')}"
        )
        run_dir = Path(args.out_dir) / name
        for k in range(2, 1000):  # a default name never reuses a folder (two runs in 1 s)
            if args.run_name or not run_dir.exists():
                break
            run_dir = Path(args.out_dir) / f"{name}-{k}"
        run_dir.mkdir(parents=True, exist_ok=True)
        csv_path = run_dir / "scalars.csv"
    (run_dir / "args.json").write_text(json.dumps(asdict(args), indent=2) + "\n")

    # crowd-motion variants (same area, fleet, channel; other crowd motions): the train split only
    variant_pool: list[Any] = []
    if args.train_variants > 0:
        from uavctl.variants import split, variant

        variant_pool = [variant(i) for i in split("train", args.train_variants)]
    variant_rng = np.random.default_rng([args.seed, 0x7A21])

    def mixed_trajectories(seeds: list[int]) -> np.ndarray:
        """Per episode: a variant (share `variant_share`) or the scenario's own walk."""
        out = []
        for s in seeds:
            use_variant = variant_rng.random() < args.variant_share
            sc = variant_pool[int(variant_rng.integers(len(variant_pool)))] if use_variant else None
            out.append((sc or scenario).ue_trajectory(instants, s))
        return np.stack(out)

    # seeding: everything random derives from args.seed
    torch.manual_seed(args.seed)
    rng = np.random.default_rng([args.seed, 0xD01])

    # the one TD learner (uavctl.train.td): nets, target net, Adam, replay, sampling generator
    learner = TDLearner(args, m, obs_spec.obs_dim, n_actions, device)
    q_net = learner.q_net
    if not 0.0 < args.reach_fraction_min <= 1.0:
        raise ValueError(f"reach_fraction_min = {args.reach_fraction_min}: must be in (0, 1]")
    gain_margin = None
    if args.max_loss_pct:
        from uavctl.policy.action_filter import ActionFilterError, GainMargin

        try:
            guard = GainMargin.for_observation(args.max_loss_pct, obs_spec)
        except ActionFilterError as exc:
            raise ValueError(f"max_loss_pct: {exc}") from None
        gain_margin = (guard.gain_start, guard.margin)
        learner.gain_margin = gain_margin

    if args.init_bundle and checkpoint_in is None:
        _refuse_ue_forecast(args.init_bundle)
        learner.load_bundle_weights(args.init_bundle, obs_spec)

    episode, global_step, agent_steps = 0, 0, 0
    wall_before = 0.0
    best_state: dict[str, Any] | None = None  # weights with the best validation sum rate
    best_episode, best_val = -1, -np.inf
    if checkpoint_in is not None:
        learner.load_state_dict(checkpoint_in)
        rng.bit_generator.state = json.loads(checkpoint_in["numpy_rng_json"])
        if "variant_rng_json" in checkpoint_in:  # older checkpoints restarted this draw
            variant_rng.bit_generator.state = json.loads(checkpoint_in["variant_rng_json"])
        episode = int(checkpoint_in["episode"])
        global_step = int(checkpoint_in["global_step"])
        agent_steps = int(checkpoint_in["agent_steps"])
        wall_before = float(checkpoint_in["wall_s"])
        if "loop" in checkpoint_in:  # the best weights before the end-of-run validation
            best_episode = int(checkpoint_in["loop"]["best_episode"])
            best_val = float(checkpoint_in["loop"]["best_val_sum_rate_bps"])
            best_state = checkpoint_in.get("loop_best_q_net")
        elif "best_q_net" in checkpoint_in:  # older checkpoints: after it
            best_state = checkpoint_in["best_q_net"]
            best_episode = int(checkpoint_in["best_episode"])
            best_val = float(checkpoint_in["best_val_sum_rate_bps"])

    eval_instants = args.eval_instants or instants
    eval_env = BatchedMovementEnv(scenario, 1, obs_spec, initial, eval_instants)
    eval_traj = scenario.ue_trajectory(eval_instants)[None]
    val_seeds = list(args.validation_seeds)
    if val_seeds:
        val_walks = [scenario.ue_trajectory(eval_instants, s) for s in val_seeds]
        if args.validation_variants > 0:
            from uavctl.variants import split, variant

            first = args.train_variants
            for i in split("train", first + args.validation_variants)[first:]:
                val_walks.append(variant(i).ue_trajectory(eval_instants, val_seeds[0]))
        val_env = BatchedMovementEnv(scenario, len(val_walks), obs_spec, initial, eval_instants)
        val_traj = np.stack(val_walks)

    # demonstrations from the route oracle (DQfD): fixed transitions, rebuilt from the cache on
    # resume (they are a function of the settings), pretraining only in a fresh run
    pretrain_steps = 0
    potential, potential_traj = None, None
    if args.shaping_scale > 0:
        from uavctl.train.demos import load_potential

        potential, potential_traj = load_potential(
            args, initial, instants, scenario.uav_step_m, progress=args.progress
        )
    shaping_rng = np.random.default_rng([args.seed, 0x5A4E])
    if checkpoint_in is not None and "shaping_rng_json" in checkpoint_in:
        shaping_rng.bit_generator.state = json.loads(checkpoint_in["shaping_rng_json"])
    uses_demo_transitions = args.demo_pretrain_steps > 0 or args.demo_batch_share > 0
    if (args.demo_walks > 0 or args.demo_variants > 0) and uses_demo_transitions:
        from uavctl.train.demos import load_demonstrations

        demos = load_demonstrations(args, scenario, obs_spec, initial, instants,
                                    progress=args.progress)  # fmt: skip
        learner.set_demonstrations(*demos)
        if checkpoint_in is None:
            pretrain_steps = args.demo_pretrain_steps

    csv_file = csv_path.open("w" if checkpoint_in is None else "a", newline="")
    writer = csv.writer(csv_file)
    if checkpoint_in is None:
        writer.writerow(["episode", "global_step", "wall_s", "name", "value"])
    tb = _maybe_tensorboard(run_dir)

    def log(name: str, value: float) -> None:
        writer.writerow(
            [
                episode,
                global_step,
                f"{wall_before + time.perf_counter() - t0:.3f}",
                name,
                f"{value:.6g}",
            ]
        )
        if tb is not None:
            tb.add_scalar(name, value, episode)

    def loop_state() -> dict[str, Any]:
        """What a resume continues from: the best weights so far and the scalars' length."""
        csv_file.flush()
        return {
            "loop": {"best_episode": best_episode, "best_val_sum_rate_bps": best_val},
            **({"loop_best_q_net": best_state} if best_state is not None else {}),
            "scalars_bytes": csv_path.stat().st_size,
        }

    def save_checkpoint(loop: dict[str, Any], stopped_on: str | None = None) -> Path:
        """`stopped_on`: why the run ended (None: a checkpoint written while it runs)."""
        path = run_dir / "checkpoint.pt"
        tmp = path.with_suffix(".pt.tmp")
        torch.save(
            {
                "format": CHECKPOINT_FORMAT,
                "args_json": json.dumps(asdict(args)),
                "observation_json": json.dumps(obs_spec.to_json()),
                "initial_uav_xy_m": torch.as_tensor(initial),
                "scenario_name": scenario.name,
                "scenario_hash": scenario.content_hash,
                "step_m": scenario.uav_step_m,
                **learner.state_dict(),  # q_net, target_net, optimizer, replay, generator
                "numpy_rng_json": json.dumps(rng.bit_generator.state),
                "variant_rng_json": json.dumps(variant_rng.bit_generator.state),
                "shaping_rng_json": json.dumps(shaping_rng.bit_generator.state),
                "episode": episode,
                "global_step": global_step,
                "agent_steps": agent_steps,
                "wall_s": wall_before + time.perf_counter() - t0,
                "last_eval_sum_rate_bps": last_eval,
                "stopped_on": stopped_on,
                **(
                    {
                        "best_q_net": best_state,
                        "best_episode": best_episode,
                        "best_val_sum_rate_bps": best_val,
                        "validation_seeds": torch.as_tensor(val_seeds),
                    }
                    if best_state is not None
                    else {}
                ),
                # what a resume takes: the state before the end-of-run validation
                **loop,
            },
            tmp,
        )
        tmp.replace(path)
        return path

    n_batches_total = -(-args.episodes // args.n_envs)
    total_episodes = n_batches_total * args.n_envs
    last_eval = float("nan")
    t0 = time.perf_counter()
    bar = tqdm(
        total=total_episodes,
        initial=episode,
        disable=not args.progress,
        unit="ep",
        dynamic_ncols=True,
    )
    loss_sum, loss_n = 0.0, 0

    def evaluates_at(after_episode: int) -> bool:
        """The periodic evaluation falls in the batch that ends at `after_episode`."""
        every = args.eval_every_episodes
        return bool(every) and after_episode % every < args.n_envs

    def evaluate() -> None:
        """Greedy evaluation, and validation (keeping the best weights)."""
        nonlocal last_eval, best_val, best_episode, best_state
        last_eval, _ = greedy_eval(q_net, eval_env, eval_traj, device, gain_margin)
        log("charts/eval_sum_rate_bps", last_eval)
        if val_seeds:
            val, _ = greedy_eval(q_net, val_env, val_traj, device, gain_margin)
            log("charts/val_sum_rate_bps", val)
            if val > best_val:
                best_val, best_episode = val, episode
                best_state = {k: v.detach().cpu().clone() for k, v in q_net.state_dict().items()}

    if args.init_bundle and checkpoint_in is None and val_seeds:
        # the starting bundle is a candidate too: fine-tuning exports it if nothing beats it
        val, _ = greedy_eval(q_net, val_env, val_traj, device, gain_margin)
        log("charts/init_val_sum_rate_bps", val)
        log("charts/val_sum_rate_bps", val)
        best_val, best_episode = val, 0
        best_state = {k: v.detach().cpu().clone() for k, v in q_net.state_dict().items()}
    if pretrain_steps:
        margin_sum = agree_sum = 0.0
        for step in tqdm(range(pretrain_steps), disable=not args.progress, unit="step",
                         desc="demonstrations", dynamic_ncols=True):  # fmt: skip
            learner.update(demo_only=True)
            loss_sum += learner.last_loss
            margin_sum += learner.last_margin_loss
            agree_sum += learner.last_demo_agreement
            loss_n += 1
            if (step + 1) % 500 == 0 or step + 1 == pretrain_steps:
                log("pretrain/td_loss", loss_sum / loss_n)
                log("pretrain/margin_loss", margin_sum / loss_n)
                log("pretrain/demo_agreement", agree_sum / loss_n)
                loss_sum = margin_sum = agree_sum = 0.0
                loss_n = 0
        global_step_pre = learner.update_step
        log("pretrain/steps", float(global_step_pre))
        if val_seeds:  # the demonstrations alone may already be the best weights
            val, _ = greedy_eval(q_net, val_env, val_traj, device, gain_margin)
            log("charts/val_sum_rate_bps", val)
            if val > best_val:
                best_val, best_episode = val, 0
                best_state = {k: v.detach().cpu().clone() for k, v in q_net.state_dict().items()}
        csv_file.flush()
    # the budget is checked between batches (a batch is never cut), as the deep-set trainer does
    while episode < total_episodes and not wall_budget_spent(
        args.max_wall_s, wall_before + time.perf_counter() - t0
    ):
        eps = epsilon_at(args, episode)
        seeds = [training_walk_seed(args.seed, episode + e) for e in range(args.n_envs)]
        if potential is not None and potential_traj is not None:
            rows = np.where(
                shaping_rng.random(args.n_envs) < args.shaping_share,
                shaping_rng.integers(0, len(potential_traj), args.n_envs),
                -1,
            )
            if variant_pool:
                walks = mixed_trajectories(seeds)
            else:
                walks = np.stack([scenario.ue_trajectory(instants, s) for s in seeds])
            walks[rows >= 0] = potential_traj[rows[rows >= 0]]
            obs = env.set_trajectories(walks)
            env.set_potential(potential, rows)
        elif variant_pool:
            obs = env.set_trajectories(mixed_trajectories(seeds))
        else:
            obs = env.reset(seeds)
        if args.reach_fraction_min < 1.0:  # its own generator per batch: resume draws the same
            reach_rng = np.random.default_rng([args.seed, 0x2EAC, episode])
            env.reach_fraction = reach_rng.uniform(args.reach_fraction_min, 1.0, args.n_envs)
        ep_rates = np.zeros(args.n_envs)
        ep_rewards = np.zeros(args.n_envs)
        done = False
        window = NStepWindow(args.n_step, args.gamma)  # n = 1: the plain transition
        while not done:
            obs_t = torch.as_tensor(obs.transpose(1, 0, 2), device=device)  # (M, E, D)
            greedy = learner.greedy(obs_t).cpu().numpy().T  # (E, M)
            explore = rng.random(greedy.shape) < eps
            actions = np.where(explore, rng.integers(0, n_actions, greedy.shape), greedy)
            next_obs, rewards, sum_rate_bps, done = env.step(actions)
            ep_rates += sum_rate_bps
            ep_rewards += rewards.sum(axis=1)
            next_t = torch.as_tensor(next_obs.transpose(1, 0, 2), device=device)
            full = window.push(obs_t, actions.T, rewards.T, next_t)
            if full is not None:
                learner.memory.add(*full)
            obs = next_obs
            global_step += 1
            agent_steps += args.n_envs * m
            # simulated episodes are long: wait for a full mini-batch too (a flight cannot)
            if learner.memory.size.min() < max(args.learning_starts, args.batch_size):
                continue
            for _ in range(args.updates_per_instant):
                learner.update()
                loss_sum += learner.last_loss
                loss_n += 1
        if learner.demo_memory is not None and loss_n:
            log("losses/demo_margin_loss", learner.last_margin_loss)
            log("charts/demo_agreement", learner.last_demo_agreement)
        # one row per finished episode (E of them per batch)
        for e in range(args.n_envs):
            episode += 1
            log("charts/episode_sum_rate_bps", ep_rates[e] / instants)
            log("charts/episode_reward", ep_rewards[e] / m)
        log("charts/epsilon", eps)
        if loss_n:
            log("losses/td_loss", loss_sum / loss_n)
            loss_sum, loss_n = 0.0, 0
        elapsed = wall_before + time.perf_counter() - t0
        log("charts/agent_steps_per_s", agent_steps / max(elapsed, 1e-9))
        if evaluates_at(episode):
            evaluate()
        bar.update(args.n_envs)
        bar.set_postfix(
            sum_rate_mbps=f"{ep_rates.mean() / instants / 1e6:.1f}",
            eval_mbps=f"{last_eval / 1e6:.1f}",
            eps=f"{eps:.2f}",
        )
        csv_file.flush()
        if (
            args.checkpoint_every_episodes
            and episode % args.checkpoint_every_episodes < args.n_envs
        ):
            save_checkpoint(loop_state())
    bar.close()
    # a resume continues from here: the validation that ends a run at an episode the period
    # skips is not in the straight run there (it would change the best weights and the rows)
    loop_end = loop_state()
    stopped_on = STOPPED_ON_EPISODES if episode >= total_episodes else STOPPED_ON_WALL
    if stopped_on == STOPPED_ON_WALL:  # after loop_end: a resume cuts this row off again
        log("run/stopped_on_max_wall_s", args.max_wall_s)
    if args.eval_every_episodes and not evaluates_at(episode):
        evaluate()
    if not args.eval_every_episodes:
        last_eval, _ = greedy_eval(q_net, eval_env, eval_traj, device, gain_margin)
    checkpoint = save_checkpoint(loop_end, stopped_on)
    csv_file.close()
    if tb is not None:
        tb.close()
    plot_training_curve(
        read_scalars(csv_path), run_dir / "training_curve.png", f"{scenario.name} / {args.preset}"
    )
    wall_s = wall_before + time.perf_counter() - t0
    return TrainResult(run_dir, checkpoint, last_eval, episode, wall_s, agent_steps, stopped_on)


def _maybe_tensorboard(run_dir: Path) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # TensorBoard is optional: CSV always
        return None
    return SummaryWriter(str(run_dir / "tb"))


def read_scalars(csv_path: Path) -> dict[str, list[tuple[int, float]]]:
    out: dict[str, list[tuple[int, float]]] = {}
    with csv_path.open() as f:
        for row in csv.DictReader(f):
            out.setdefault(row["name"], []).append((int(row["episode"]), float(row["value"])))
    return out


# --- command line ------------------------------------------------------------------------------


@dataclass
class _PresetFlag:
    """`--preset` alone: read first, it picks the defaults the whole command line starts from."""

    preset: PresetName = "paper"


def preset_defaults(argv: Sequence[str], prog: str) -> Args:
    """The `Args` a command line starts from: the defaults of the preset it names (`--preset`,
    parsed by tyro, every other flag left for the full parse). Handed to `tyro.cli(default=…)`,
    they make a preset fill exactly the fields the command line does not set."""
    chosen, _ = tyro.cli(
        _PresetFlag, args=list(argv), prog=prog, add_help=False, return_unknown_args=True
    )
    return make_args(chosen.preset)


def given_fields(argv: Sequence[str], cls: type = Args) -> set[str]:
    """The fields of `cls` that `argv` sets by flag (`--name V`, `--name=V`, `--no-name`; tyro
    takes `_` for `-`). tyro returns values only, and a few checks need to know what was given
    (`--out` against `--out-dir`/`--run-name`; `--episodes` with `--resume`)."""
    names = {f.name for f in dataclasses.fields(cls)}
    given = set()
    for token in argv:
        if token == "--":
            break
        if not token.startswith("--"):
            continue
        name = token[2:].partition("=")[0].replace("-", "_")
        if name not in names and name.startswith("no_") and name[3:] in names:
            name = name[3:]
        if name in names:
            given.add(name)
    return given


def parse_args(argv: Sequence[str] | None = None, prog: str = "python -m uavctl.train.dqn") -> Args:
    """`Args` from a command line (tyro): the preset's defaults, then every flag given."""
    raw = list(sys.argv[1:] if argv is None else argv)
    args = tyro.cli(
        Args, args=raw, default=preset_defaults(raw, prog), prog=prog, description=__doc__
    )
    args.command = ["uavctl", "train", *raw]
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    result = train(args)
    print(
        f"{result.episodes} episodes in {result.wall_s:.0f} s; greedy eval sum rate "
        f"{result.final_eval_sum_rate_bps / 1e6:.2f} Mbit/s; checkpoint {result.checkpoint}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
