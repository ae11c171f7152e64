"""The gain-margin teacher distilled into the plain deep set: `dqn-fleet-guard`'s moves at
`dqn-fleet`'s cost.

`dqn-fleet-guard` beats K-means on the large fleets because its action filter scores every move
of every UAV with the network model (M·5 sum-rate changes per instant: 341 ms for 64 UAVs over
20 000 UEs). The network alone (`dqn-fleet`, 1 ms) reads only the `ego-set` v1 densities and
falls below K-means there. This trains that network to choose what the guard chooses, by DAgger
(Ross et al., 2011) over the random fleets of `uavctl.train.fleet`:

    round 0:  the teacher flies `--episodes` windows of random fleets; every instant, every UAV's
              `ego-set` v1 row is stored with the teacher's move and the five move gains (which
              the teacher's `ego-set` v2 observation carries anyway);
    round r:  the student (greedy, no filter) flies `--round-episodes` new windows; the teacher,
              run from the student's positions, labels every instant; the data are aggregated;
    after each round: the network is fitted (continuing from the last weights) by cross-entropy
              against a soft target, half the teacher's move and half softmax(gain / τ) over the
              five moves, so that a near-tie costs little; then flown on validation fleets, its
              sum rate divided by the teacher's on the same windows; the best round is exported.

Training fleets use their own index range (`DISTIL_INDEX_BASE`), validation fleets the fleet
trainer's validation range (`VALIDATION_INDEX_BASE`), never the scenarios results are reported on
(paper, large, huge). `--variant-share S` draws that share of each round's windows from the
paper's crowd-motion variants instead (`uavctl.variants`, train split 0–8999 in order; 9000–9007
validate, beside the fleets, each half of the score), never paper.toml itself; `--paper-share S`
that share from scenarios/paper.toml itself, on training walks from 10 000 on (walks 101–103
validate; the reported walks 1–6 are never flown). The groups flown count equally in the
validation score. The bundle keeps
the parent's network, observation and trained ranges, and starts with empty `results`
(`uavctl bundle measure` writes them).

    python -m uavctl.train.fleet_distil --out runs/fleet-distil --jobs 2
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from uavctl.io import atomic_write_json
from uavctl.netmodel.reward import RATE_CHANGE_CLIP
from uavctl.plotting.rates import plot_distil_rounds
from uavctl.train.dagger import in_parallel, log_row
from uavctl.train.fleet import VALIDATION_INDEX_BASE

DISTIL_INDEX_BASE = 100_000  # training fleets of this trainer (the fleet trainer's start at 0)
ROW_WEIGHTINGS = ("window", "row")
VALIDATION_OFFSET = 900  # validation fleets: VALIDATION_INDEX_BASE + 900 + i
# a task index from here on is the paper crowd variant (index − VARIANT_TASK_BASE)
VARIANT_TASK_BASE = 1_000_000_000
VARIANT_VALIDATION = range(9000, 9008)  # train-split variants never flown in training here
# a task index from here on is scenarios/paper.toml on walk (index − PAPER_TASK_BASE): training
# walks from PAPER_TRAIN_WALKS on, validation walks 101–103, never the reported walks 1–6
PAPER_TASK_BASE = 2_000_000_000
PAPER_TRAIN_WALKS = 10_000
PAPER_VALIDATION_WALKS = (101, 102, 103)


@dataclass
class DistilArgs:
    teacher: str = "policies/dqn-fleet-guard"  # a gain-margin bundle over `ego-set` v2
    init_bundle: str = "policies/dqn-fleet"  # the student's network and first weights
    episodes: int = 900  # round 0: windows flown by the teacher
    rounds: int = 6  # DAgger rounds after round 0
    round_episodes: int = 450  # windows flown by the student per round
    window_instants: int = 50  # instants per window (from a random instant of the horizon)
    validation_episodes: int = 16
    gradient_steps: int = 8000  # per round, on all data so far
    batch_size: int = 1024  # rows (UAV-instants) per mini-batch
    learning_rate: float = 1e-3
    soft_share: float = 0.5  # weight of softmax(gain / τ) in the target (the rest: the move)
    soft_tau_points: float = 0.5  # τ in fleet-scaled points (`ego-set` v2 gains × 10)
    # "row": every stored row equally, so a 64-UAV window weighs 32× a 2-UAV one (the shipped
    # `dqn-fleet-distil`); "window": every flown window equally (docs/fleet.md: better on
    # large.toml, worse on paper.toml)
    row_weighting: str = "row"
    # share of each round's windows drawn from the paper's crowd-motion variants (train split,
    # `uavctl.variants`) instead of random fleets; with it, 8 more variants validate
    variant_share: float = 0.0
    # share of each round's windows flown on scenarios/paper.toml itself (training walks
    # ≥ PAPER_TRAIN_WALKS); with it, walks 101–103 validate
    paper_share: float = 0.0
    jobs: int = 1  # windows flown in parallel processes
    seed: int = 1
    out: str = "runs/fleet-distil"
    command: list[str] = field(default_factory=list)


def parent_fleet_args(bundle_dir: str) -> SimpleNamespace:
    """The fleet trainer's arguments recorded in a bundle: the random-fleet family it drew."""
    meta = json.loads((Path(bundle_dir) / "policy.json").read_text(encoding="utf-8"))
    return SimpleNamespace(**meta["training"])


def rollout(
    index: int,
    args: DistilArgs,
    weights: dict[str, NDArray[np.float32]] | None,
    seed: int,
) -> dict[str, Any]:
    """Fly one window of random fleet `index`: the student if `weights` is given, else the
    teacher. Returns the student's rows (N, D) float32, the teacher's moves (N,), the five move
    gains (N, 5) and the mean-channel sum rate averaged over the window."""
    from uavctl.netmodel.network import sum_rate
    from uavctl.planners import planning_context
    from uavctl.planners.dqn import DQNPlanner
    from uavctl.policy import load_bundle
    from uavctl.policy.deepset import DeepSetSpec
    from uavctl.train.fleet import random_fleet_scenario, random_start

    torch.set_num_threads(1)
    fleet = parent_fleet_args(args.init_bundle)
    walk_seed: int | None = None
    if index >= PAPER_TASK_BASE:
        from uavctl.scenario import load_scenario

        scenario = load_scenario("paper")
        walk_seed = index - PAPER_TASK_BASE
    elif index >= VARIANT_TASK_BASE:
        from uavctl.variants import variant

        scenario = variant(index - VARIANT_TASK_BASE)
    else:
        scenario = random_fleet_scenario(fleet, index)
    rng = np.random.default_rng([index, seed, 0xD157])
    n_t = scenario.instants
    window = min(args.window_instants, n_t)
    start = int(rng.integers(0, n_t - window + 1))
    drawn = int(rng.integers(1 << 31))  # drawn even for a paper task: same stream after it
    walk = scenario.ue_trajectory(start + window, drawn if walk_seed is None else walk_seed)
    uav = random_start(scenario, walk[start], rng)
    teacher = DQNPlanner.from_bundle(args.teacher, planning_context(scenario), scenario)
    student = load_bundle(args.init_bundle).network
    assert isinstance(student, DeepSetSpec)  # `train` checks it before any window is flown
    read = student.obs_dim
    network = scenario.network()
    rows, labels, gains, rates = [], [], [], []
    for t in range(start, start + window):
        obs = teacher.observation(uav, walk[t], t)  # ego-set v2: v1 rows, then the gains
        move = teacher.bundle.act(obs)
        rows.append(obs[:, :read])
        labels.append(move)
        gains.append(obs[:, read : read + 5])
        if weights is not None:
            move = np.argmax(student.forward_numpy(weights, obs[:, :read]), axis=1)
        uav = teacher.apply_actions(uav, move)
        rates.append(sum_rate(network, walk[t], uav))
    return {
        "index": index,
        "n_uavs": scenario.n_uavs,
        "obs": np.concatenate(rows).astype(np.float32),
        "labels": np.concatenate(labels).astype(np.int64),
        "gains": np.concatenate(gains).astype(np.float32),
        "sum_rate_bps": float(np.mean(rates)),
    }


def soft_targets(
    labels: torch.Tensor, gains: torch.Tensor, share: float, tau_points: float
) -> torch.Tensor:
    """(B,) teacher moves, (B, 5) `ego-set` v2 gains → (B, 5) target distributions."""
    hard = torch.nn.functional.one_hot(labels, gains.shape[-1]).float()
    if share <= 0.0:
        return hard
    soft = torch.softmax(gains * RATE_CHANGE_CLIP / tau_points, dim=-1)
    return share * soft + (1.0 - share) * hard


def row_sampler(
    n_rows: int,
    window_rows: list[int] | None,
    row_weighting: str,
    batch_size: int,
    rng: np.random.Generator,
) -> Callable[[], NDArray[np.int64]]:
    """A function drawing one mini-batch of row indices: uniformly over rows ("row", or no
    `window_rows`), or ("window") a uniformly drawn window, then a uniform row of it."""
    if row_weighting == "row" or not window_rows:
        return lambda: rng.integers(0, n_rows, min(batch_size, n_rows))
    sizes = np.asarray(window_rows, dtype=np.int64)
    if int(sizes.sum()) != n_rows:
        raise ValueError(f"window_rows sum to {int(sizes.sum())}, not the {n_rows} rows")
    cdf = np.cumsum(np.repeat(1.0 / sizes, sizes))
    cdf /= cdf[-1]
    return lambda: np.minimum(
        np.searchsorted(cdf, rng.random(batch_size), side="right"), n_rows - 1
    ).astype(np.int64)


def fit(
    spec: Any,
    weights: dict[str, NDArray[np.float32]],
    obs: NDArray[np.float32],
    labels: NDArray[np.int64],
    gains: NDArray[np.float32],
    args: DistilArgs,
    rng: np.random.Generator,
    window_rows: list[int] | None = None,
) -> tuple[dict[str, NDArray[np.float32]], float]:
    """Cross-entropy of the network's moves (Q outputs as logits) against `soft_targets`;
    returns the new weights and the share of rows whose argmax is the teacher's move.
    `window_rows` (rows of each flown window, in order) with `row_weighting` "window": each
    mini-batch row is drawn from a uniformly drawn window."""
    from uavctl.policy.deepset import torch_module

    net = torch_module(spec, weights)
    opt = torch.optim.Adam(net.parameters(), lr=args.learning_rate)
    x, y, g = torch.from_numpy(obs), torch.from_numpy(labels), torch.from_numpy(gains)
    n = len(x)
    draw = row_sampler(n, window_rows, args.row_weighting, args.batch_size, rng)
    for _ in range(args.gradient_steps):
        idx = torch.from_numpy(draw())
        target = soft_targets(y[idx], g[idx], args.soft_share, args.soft_tau_points)
        loss = -(target * torch.log_softmax(net(x[idx]), dim=-1)).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        hits = sum(
            int((net(x[i : i + 65536]).argmax(-1) == y[i : i + 65536]).sum())
            for i in range(0, n, 65536)
        )
    return net.numpy_weights(), hits / max(n, 1)


def train(args: DistilArgs) -> Path:
    """Run the distillation (module docstring); returns the exported bundle's folder."""
    from uavctl.policy import load_bundle

    parent = load_bundle(args.init_bundle)
    teacher = load_bundle(args.teacher)
    if not parent.fleet_agnostic or parent.action_filter is not None:
        raise ValueError(f"{args.init_bundle}: the student must be an unfiltered deep set")
    if teacher.action_filter is None or teacher.network.obs_dim < parent.network.obs_dim + 5:
        raise ValueError(
            f"{args.teacher}: the teacher must be a gain-margin bundle whose observation is the "
            "student's followed by the five move gains (`uavctl bundle guard`)"
        )
    if args.row_weighting not in ROW_WEIGHTINGS:
        raise ValueError(
            f"row_weighting: {args.row_weighting!r} is not one of {', '.join(ROW_WEIGHTINGS)}"
        )
    for name in ("variant_share", "paper_share"):
        if not 0.0 <= getattr(args, name) <= 1.0:
            raise ValueError(f"{name}: {getattr(args, name)!r} is not in [0, 1]")
    if args.variant_share + args.paper_share > 1.0:
        raise ValueError(
            f"variant_share + paper_share: {args.variant_share + args.paper_share!r} is over 1"
        )
    n_variants = round(args.variant_share * args.episodes)
    n_variants += args.rounds * round(args.variant_share * args.round_episodes)
    if n_variants > VARIANT_VALIDATION.start:
        raise ValueError(
            f"variant_share: {args.variant_share!r} flies {n_variants} variants, more than the "
            f"{VARIANT_VALIDATION.start} train-split variants before the validation ones"
        )
    out = Path(args.out)
    if out.exists():
        raise FileExistsError(f"{out}: exists; distillation writes a new run folder")
    out.mkdir(parents=True)
    atomic_write_json(out / "args.json", asdict(args))
    log = out / "log.jsonl"
    rng = np.random.default_rng(args.seed)
    torch.manual_seed(args.seed)
    t0 = time.perf_counter()
    val_index = [
        VALIDATION_INDEX_BASE + VALIDATION_OFFSET + i for i in range(args.validation_episodes)
    ]
    if args.variant_share > 0.0:
        val_index += [VARIANT_TASK_BASE + i for i in VARIANT_VALIDATION]
    if args.paper_share > 0.0:
        val_index += [PAPER_TASK_BASE + w for w in PAPER_VALIDATION_WALKS]
    teacher_val = in_parallel(rollout, args.jobs, [(i, args, None, args.seed) for i in val_index])

    def validate(weights: dict[str, NDArray[np.float32]]) -> float:
        runs = in_parallel(rollout, args.jobs, [(i, args, weights, args.seed) for i in val_index])
        ratios = np.array(
            [r["sum_rate_bps"] / t["sum_rate_bps"] for r, t in zip(runs, teacher_val, strict=True)]
        )
        # random fleets, crowd variants and the paper's walks count equally, where flown
        group = np.array(
            [2 if i >= PAPER_TASK_BASE else 1 if i >= VARIANT_TASK_BASE else 0 for i in val_index]
        )
        return float(np.mean([ratios[group == g].mean() for g in np.unique(group)]))

    weights = parent.weights
    best = {"round": "parent", "val_ratio_to_teacher": validate(weights), "weights": weights}
    log_row(log, {"round": "parent", "val_ratio_to_teacher": best["val_ratio_to_teacher"],
               "wall_s": time.perf_counter() - t0})  # fmt: skip
    data: dict[str, list[NDArray[Any]]] = {"obs": [], "labels": [], "gains": []}
    next_index = DISTIL_INDEX_BASE
    next_variant = 0  # train-split variants, in order
    next_paper_walk = PAPER_TRAIN_WALKS
    rounds_log: list[dict[str, Any]] = [
        {"round": "parent", "val_ratio_to_teacher": best["val_ratio_to_teacher"]}
    ]
    for r in range(args.rounds + 1):
        n_ep = args.episodes if r == 0 else args.round_episodes
        flier = None if r == 0 else weights
        n_var = round(args.variant_share * n_ep)
        n_paper = round(args.paper_share * n_ep)
        n_fleets = n_ep - n_var - n_paper
        tasks = [(next_index + i, args, flier, args.seed) for i in range(n_fleets)]
        tasks += [
            (VARIANT_TASK_BASE + next_variant + i, args, flier, args.seed) for i in range(n_var)
        ]
        tasks += [
            (PAPER_TASK_BASE + next_paper_walk + i, args, flier, args.seed) for i in range(n_paper)
        ]
        next_index += n_fleets
        next_variant += n_var
        next_paper_walk += n_paper
        runs = in_parallel(rollout, args.jobs, tasks)
        for k in data:
            data[k] += [run[k] for run in runs]
        obs = np.concatenate(data["obs"])
        weights, accuracy = fit(
            parent.network, weights, obs, np.concatenate(data["labels"]),
            np.concatenate(data["gains"]), args, rng, [len(o) for o in data["obs"]],
        )  # fmt: skip
        val = validate(weights)
        row = {
            "round": r, "flown_by": "student" if r else "teacher", "rows": len(obs),
            "train_accuracy": accuracy, "val_ratio_to_teacher": val,
            "wall_s": time.perf_counter() - t0,
        }  # fmt: skip
        rounds_log.append(row)
        log_row(log, row)
        plot_distil_rounds(rounds_log, out / "rounds.png", f"distilling {args.teacher}")
        if val > best["val_ratio_to_teacher"]:
            best = {"round": r, "val_ratio_to_teacher": val, "weights": weights}
    return _save(out / "bundle", parent, teacher, args, best, rounds_log, time.perf_counter() - t0)


def _save(
    where: Path,
    parent: Any,
    teacher: Any,
    args: DistilArgs,
    best: dict[str, Any],
    rounds_log: list[dict[str, Any]],
    wall_s: float,
) -> Path:
    from uavctl.policy.bundle import save_bundle
    from uavctl.train.export import package_versions

    keep = ("preset", "step_m", "scenario", "fleet_agnostic", "trained_ranges")
    meta: dict[str, Any] = {k: parent.metadata[k] for k in keep if k in parent.metadata}
    meta["preset"] = "dqn-fleet-distil"
    meta["training"] = {
        **parent.metadata["training"],
        "method": "fleet-distil",
        "parent": args.init_bundle,
        "parent_weights_sha256": parent.metadata.get("weights", {}).get("sha256"),
        "teacher": args.teacher,
        "teacher_weights_sha256": teacher.metadata.get("weights", {}).get("sha256"),
        "distil": {k: v for k, v in asdict(args).items() if k != "command"},
    }
    meta["training_progress"] = {
        "complete": True,
        "wall_s": wall_s,
        "rounds": rounds_log,
        "exported": {
            "weights": "best on validation (the parent included)",
            "round": best["round"],
            "val_ratio_to_teacher": best["val_ratio_to_teacher"],
        },
    }
    meta["results"] = {}
    meta["command"] = args.command or []
    meta["export_command"] = args.command or []
    meta["packages"] = package_versions()
    extra = {"rounds.png": (where.parent / "rounds.png").read_bytes()}
    return save_bundle(
        where, parent.network, parent.observation, best["weights"], meta, extra_files=extra
    )


def main(argv: list[str] | None = None) -> int:
    d = DistilArgs()
    p = argparse.ArgumentParser(
        prog="python -m uavctl.train.fleet_distil", description=__doc__.split("\n")[0]
    )
    for name, value in asdict(d).items():
        if name == "command":
            continue
        choices = ROW_WEIGHTINGS if name == "row_weighting" else None
        p.add_argument(
            "--" + name.replace("_", "-"), type=type(value), default=value, choices=choices
        )
    a = vars(p.parse_args(argv))
    args = DistilArgs(
        **a, command=["python", "-m", "uavctl.train.fleet_distil", *(argv or sys.argv[1:])]
    )
    print(train(args))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
