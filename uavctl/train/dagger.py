"""DAgger: a bundle's per-UAV networks trained to imitate a causal teacher planner.

The route oracle's moves depend on the future walk, so cloning them gives labels a policy cannot
explain from the present (measured in docs/dqn.md: 0.65 of dqn-crowd). A causal teacher — the
receding-horizon `predictive` planner, which sees only the snapshots so far — has no such
problem. DAgger (Ross et al., 2011) fixes the other weakness of cloning, compounding errors: the
teacher labels the states the *student* visits.

    iteration 0: the teacher flies the training episodes; every instant, every UAV's observation
                 (the bundle's own encoding) is stored with the teacher's move as the label;
    iteration i: the student (greedy) flies them; the teacher, run alongside from the student's
                 positions, labels every instant; the data are aggregated;
    after each:  the networks are trained by cross-entropy on all data so far (the Q head's
                 outputs as logits: the greedy action is the predicted teacher move), and the
                 student is scored on validation episodes; the best, the parent included, is kept.

Training episodes are walks of the scenario (seeds disjoint from the evaluated walks 1–3 and the
validation walks) and train-split crowd variants (`uavctl.variants`); validation uses other
walks and variants, never held-out ones. `python -m uavctl.train.dagger --help`.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from uavctl.io import atomic_write_json
from uavctl.planners import planning_context
from uavctl.planners.dqn import DQNPlanner
from uavctl.policy import PolicyBundle, load_bundle
from uavctl.policy.bundle import save_bundle
from uavctl.train.demos import DemoWalk

FloatArray = NDArray[np.float64]
HELD_OUT_WALKS = frozenset({1, 2, 3})  # the evaluation walks of docs/dqn.md


@dataclass
class DaggerArgs:
    init_bundle: str = "policies/dqn-crowd"  # the student's start (its encoding and network)
    teacher: str = "predictive"  # a causal planner spec (no future walk)
    walks: tuple[int, ...] = (201, 202, 203, 204)  # training walks of the bundle's scenario
    variants: tuple[int, ...] = (0, 1, 2, 3)  # train-split crowd variants (`variant:I`)
    validation_walks: tuple[int, ...] = (103,)
    validation_variants: tuple[int, ...] = (64, 65)
    iterations: int = 3  # DAgger rounds after the teacher's own (iteration 0)
    gradient_steps: int = 3000  # per round, on all data so far
    batch_size: int = 256  # instants per mini-batch (every UAV's row of each)
    learning_rate: float = 1e-3
    instants: int | None = None  # episode length (default: the scenario's T)
    jobs: int = 1  # episodes rolled out in parallel processes
    seed: int = 1
    out: str = "runs/dagger"  # run folder (data, log, candidate bundles)
    command: list[str] = field(default_factory=list)


def _episodes(
    scenario_path: str, walks: tuple[int, ...], variants: tuple[int, ...]
) -> list[DemoWalk]:
    """Episodes as (scenario, walk seed): the scenario's walks, then each variant's own walk."""
    from uavctl.variants import load_variant

    out = [DemoWalk(scenario_path, int(w)) for w in walks]
    for i in variants:
        spec = f"variant:{int(i)}"
        out.append(DemoWalk(spec, int(load_variant(spec).seeds.walk)))
    return out


def move_labels(bundle: PolicyBundle, from_xy_m: FloatArray, to_xy_m: FloatArray) -> NDArray:
    """The action index of each UAV's move from `from_xy_m` to `to_xy_m` (the nearest move of
    the bundle's action table: a teacher on the step lattice moves exactly one of them)."""
    moves = bundle.moves * bundle.step_m  # (A, 2)
    delta = np.asarray(to_xy_m, dtype=np.float64) - np.asarray(from_xy_m, dtype=np.float64)
    err = np.linalg.norm(delta[:, None, :] - moves[None], axis=-1)
    return np.argmin(err, axis=1).astype(np.int64)


def rollout(
    episode: DemoWalk,
    bundle_dir: str,
    weights: list[tuple[NDArray, NDArray]] | None,
    teacher_spec: str | None,
    student_flies: bool,
    instants: int | None,
) -> dict[str, Any]:
    """Fly one episode: the student (or, if not `student_flies`, the teacher) moves the UAVs;
    with a teacher, every instant's observations are labelled with its moves. Returns the
    observations (T, M, D) float32, labels (T, M) and the mean-channel sum rate per instant."""
    from uavctl.netmodel.network import sum_rate
    from uavctl.planners import make_planner
    from uavctl.train.reference import initial_positions
    from uavctl.variants import load_variant

    torch.set_num_threads(1)
    scenario = load_variant(episode.scenario)
    context = planning_context(scenario)
    network = scenario.network()
    student = DQNPlanner.from_bundle(bundle_dir, context, scenario)
    if weights is not None:
        student.set_weights(weights)
    teacher = make_planner(teacher_spec, context, scenario) if teacher_spec else None
    if teacher is not None and getattr(teacher, "uses_future_walk", False):
        raise ValueError(
            f"teacher {teacher_spec}: it reads the future walk; DAgger needs a causal one"
        )
    n_t = instants or scenario.instants
    walk = scenario.ue_trajectory(n_t, episode.walk_seed)
    uav = initial_positions(scenario)
    if teacher is not None:
        teacher.reset(uav)
    student.reset(uav)
    obs_rows, labels, rates = [], [], np.empty(n_t)
    for t in range(n_t):
        obs = student.observation(uav, walk[t], t)
        target = None
        if teacher is not None:
            target = np.asarray(teacher.plan(walk[t], uav, t), dtype=np.float64)
            obs_rows.append(obs)
            labels.append(move_labels(student.bundle, uav, target))
        if student_flies or target is None:
            uav = student.apply_actions(uav, student.bundle.act(obs))
        else:
            uav = target
        rates[t] = sum_rate(network, walk[t], uav)
    return {
        "episode": episode.label,
        "obs": np.asarray(obs_rows, dtype=np.float32),
        "labels": np.asarray(labels, dtype=np.int64),
        "sum_rate_bps": rates,
    }


def in_parallel(
    fn: Callable[..., dict[str, Any]], jobs: int, tasks: list[tuple[Any, ...]]
) -> list[dict[str, Any]]:
    """`fn(*task)` for every task, in order, in up to `jobs` spawned processes (each task seeds
    itself, so the results do not depend on `jobs`). Also `uavctl.train.fleet_distil`'s."""
    if jobs <= 1 or len(tasks) <= 1:
        return [fn(*t) for t in tasks]
    with mp.get_context("spawn").Pool(min(jobs, len(tasks))) as pool:
        return pool.starmap(fn, tasks, chunksize=1)


def _rollouts(jobs: int, tasks: list[tuple[Any, ...]]) -> list[dict[str, Any]]:
    return in_parallel(rollout, jobs, tasks)


def _torch_weights(weights: list[tuple[NDArray, NDArray]]) -> list[torch.nn.Parameter]:
    params = []
    for w, b in weights:
        params.append(torch.nn.Parameter(torch.tensor(np.asarray(w), dtype=torch.float32)))
        params.append(torch.nn.Parameter(torch.tensor(np.asarray(b), dtype=torch.float32)))
    return params


def _forward(params: list[torch.nn.Parameter], obs: torch.Tensor, activation: str) -> torch.Tensor:
    """Per-agent MLP: obs (A, B, D) → logits (A, B, n_actions), as `mlp_forward`."""
    h = obs
    n_layers = len(params) // 2
    for i in range(n_layers):
        h = torch.matmul(h, params[2 * i]) + params[2 * i + 1][:, None, :]
        if i < n_layers - 1:
            h = torch.relu(h) if activation == "relu" else torch.tanh(h)
    return h


def fit(
    weights: list[tuple[NDArray, NDArray]],
    activation: str,
    obs: NDArray[np.float32],
    labels: NDArray[np.int64],
    steps: int,
    batch_size: int,
    learning_rate: float,
    rng: np.random.Generator,
) -> tuple[list[tuple[NDArray, NDArray]], float]:
    """Cross-entropy on (N, M, D) observations and (N, M) teacher moves, every UAV's own net;
    returns the new weights and the final training accuracy (share of teacher moves argmax)."""
    params = _torch_weights(weights)
    opt = torch.optim.Adam(params, lr=learning_rate)
    x_all = torch.tensor(obs).transpose(0, 1)  # (M, N, D)
    y_all = torch.tensor(labels).transpose(0, 1)  # (M, N)
    n = x_all.shape[1]
    for _ in range(steps):
        idx = torch.as_tensor(rng.integers(0, n, size=min(batch_size, n)))
        logits = _forward(params, x_all[:, idx], activation)
        loss = torch.nn.functional.cross_entropy(
            logits.reshape(-1, logits.shape[-1]), y_all[:, idx].reshape(-1)
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        acc = float((_forward(params, x_all, activation).argmax(-1) == y_all).float().mean())
    out = [
        (params[2 * i].detach().numpy().copy(), params[2 * i + 1].detach().numpy().copy())
        for i in range(len(params) // 2)
    ]
    return out, acc


def log_row(path: Path, row: dict[str, Any]) -> None:
    """One JSON line appended to the run log (flushed) and echoed to stderr."""
    with path.open("a", encoding="utf-8") as f:
        f.write(json.dumps(row) + "\n")
        f.flush()
    print(json.dumps(row), file=sys.stderr, flush=True)


def train(args: DaggerArgs) -> Path:
    """Run DAgger (see the module docstring); returns the best bundle's folder."""
    parent = load_bundle(args.init_bundle)
    if parent.fleet_agnostic:
        raise ValueError(f"{args.init_bundle}: DAgger trains per-UAV bundles, not deep sets")
    overlap = HELD_OUT_WALKS & (set(args.walks) | set(args.validation_walks))
    if overlap:
        raise ValueError(f"walks {sorted(overlap)} are evaluation walks; train/validate on others")
    if set(args.walks) & set(args.validation_walks):
        raise ValueError("training and validation walks overlap")
    if set(args.variants) & set(args.validation_variants):
        raise ValueError("training and validation variants overlap")
    out = Path(args.out)
    if out.exists():
        raise FileExistsError(
            f"{out}: exists; DAgger writes a new run folder (choose another --out)"
        )
    out.mkdir(parents=True)
    atomic_write_json(out / "args.json", asdict(args))
    log = out / "log.jsonl"
    scenario_path = parent.metadata["scenario"]["path"]
    train_eps = _episodes(scenario_path, args.walks, args.variants)
    val_eps = _episodes(scenario_path, args.validation_walks, args.validation_variants)
    rng = np.random.default_rng(args.seed)
    torch.manual_seed(args.seed)
    activation = parent.network.activation  # type: ignore[union-attr]
    t0 = time.perf_counter()

    def validate(weights: Any) -> float:
        runs = _rollouts(
            args.jobs, [(e, args.init_bundle, weights, None, True, args.instants) for e in val_eps]
        )
        return float(np.mean([r["sum_rate_bps"].mean() for r in runs]))

    best_weights, best_val = parent.weights, validate(parent.weights)
    log_row(
        log,
        {"iteration": "parent", "val_sum_rate_bps": best_val, "wall_s": time.perf_counter() - t0},
    )
    weights = parent.weights
    obs_all: list[NDArray] = []
    lab_all: list[NDArray] = []
    for it in range(args.iterations + 1):
        tasks = [
            (e, args.init_bundle, weights, args.teacher, it > 0, args.instants) for e in train_eps
        ]
        runs = _rollouts(args.jobs, tasks)
        obs_all += [r["obs"] for r in runs]
        lab_all += [r["labels"] for r in runs]
        flown = float(np.mean([r["sum_rate_bps"].mean() for r in runs]))
        weights, acc = fit(
            weights, activation, np.concatenate(obs_all), np.concatenate(lab_all),
            args.gradient_steps, args.batch_size, args.learning_rate, rng,
        )  # fmt: skip
        val = validate(weights)
        if val > best_val:
            best_weights, best_val = weights, val
        # every round's student is kept (an interrupted run still has them)
        _save(out / f"round{it}", parent, args, weights, val, time.perf_counter() - t0, "last")
        log_row(log, {
            "iteration": it, "flown_by": "student" if it else "teacher",
            "train_sum_rate_bps": flown, "samples": int(sum(len(o) for o in obs_all)),
            "train_accuracy": acc, "val_sum_rate_bps": val, "best_val_sum_rate_bps": best_val,
            "wall_s": time.perf_counter() - t0,
        })  # fmt: skip
    return _save(out / "bundle", parent, args, best_weights, best_val, time.perf_counter() - t0)


def _save(
    where: Path,
    parent: PolicyBundle,
    args: DaggerArgs,
    weights: Any,
    val_sum_rate_bps: float,
    wall_s: float,
    selected: str = "best validation (the parent included)",
) -> Path:
    """A bundle of the student: the parent's encoding and network, the DAgger record, no
    `results` yet (`uavctl bundle measure` writes them, measured on it)."""
    meta: dict[str, Any] = {
        k: parent.metadata[k]
        for k in ("preset", "step_m", "scenario", "initial_uav_xy_m")
        if k in parent.metadata
    }
    meta["training"] = {
        "method": "dagger",
        "parent": str(args.init_bundle),
        "parent_weights_sha256": parent.metadata.get("weights", {}).get("sha256"),
        **{k: v for k, v in asdict(args).items() if k != "command"},
    }
    meta["training_progress"] = {
        "wall_s": wall_s,
        "val_sum_rate_bps_mean_channel": val_sum_rate_bps,
        "selected": selected,
    }
    meta["results"] = {}
    meta["command"] = args.command or []
    return save_bundle(where, parent.network, parent.observation, weights, meta, write_onnx=False)


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(v) for v in text.split(",") if v.strip()) if text else ()


def main(argv: list[str] | None = None) -> int:
    d = DaggerArgs()
    p = argparse.ArgumentParser(
        prog="python -m uavctl.train.dagger", description=__doc__.split("\n")[0]
    )
    p.add_argument("--init-bundle", default=d.init_bundle)
    p.add_argument("--teacher", default=d.teacher, help="causal planner spec, e.g. predictive:12")
    p.add_argument("--walks", default=",".join(map(str, d.walks)))
    p.add_argument("--variants", default=",".join(map(str, d.variants)))
    p.add_argument("--validation-walks", default=",".join(map(str, d.validation_walks)))
    p.add_argument("--validation-variants", default=",".join(map(str, d.validation_variants)))
    p.add_argument("--iterations", type=int, default=d.iterations)
    p.add_argument("--gradient-steps", type=int, default=d.gradient_steps)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--learning-rate", type=float, default=d.learning_rate)
    p.add_argument("--instants", type=int, default=None)
    p.add_argument("--jobs", type=int, default=d.jobs)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--out", default=d.out)
    a = p.parse_args(argv)
    args = DaggerArgs(
        init_bundle=a.init_bundle, teacher=a.teacher, walks=_ints(a.walks),
        variants=_ints(a.variants), validation_walks=_ints(a.validation_walks),
        validation_variants=_ints(a.validation_variants), iterations=a.iterations,
        gradient_steps=a.gradient_steps, batch_size=a.batch_size,
        learning_rate=a.learning_rate, instants=a.instants, jobs=a.jobs, seed=a.seed,
        out=a.out, command=["python", "-m", "uavctl.train.dagger", *(argv or sys.argv[1:])],
    )  # fmt: skip
    path = train(args)
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
