"""`uavctl train`: train DQN movement policies (the paper's preset or `dqn-grid`)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from uavctl.commands._common import (
    InputError,
    check_checkpoint,
    check_instants,
    check_output,
    load_scenario_checked,
    make_output,
    refuse,
)


def configure(parser: argparse.ArgumentParser) -> None:
    from uavctl.train.dqn import add_arguments  # stdlib-only at import: torch loads in train()

    add_arguments(parser)
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="the run folder, must be new or empty (same as --out-dir PARENT --run-name NAME); "
        "with --from-runs the fine-tuned bundle folder (default: a fresh "
        "runs/{scenario}__{preset}__{seed}__{time})",
    )
    parser.add_argument(
        "--bundle-out",
        type=Path,
        default=None,
        metavar="DIR",
        help="also export the final checkpoint as a policy bundle into DIR, must be new or empty "
        "(default: no bundle; `uavctl export` makes one later)",
    )
    parser.add_argument("--onnx", action="store_true", help="with --bundle-out: also write ONNX")
    runs = parser.add_argument_group("fine-tune offline on recorded flights (uavctl run dirs)")
    runs.add_argument(
        "--from-runs",
        nargs="+",
        default=None,
        metavar="RUN_DIR",
        help="learn from these run directories' transitions (needs --init and --out) "
        "(default: none, train in simulation)",
    )
    runs.add_argument(
        "--init",
        default=None,
        metavar="NAME|DIR",
        help="with --from-runs: the bundle to start from (default: none; required there)",
    )
    runs.add_argument(
        "--gradient-steps",
        type=int,
        default=None,
        metavar="N",
        help="gradient steps (default: 10 × updates_per_instant × transitions per agent)",
    )
    runs.add_argument(
        "--learn-set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="override a learning setting (see `uavctl run --help`), repeatable (default: the "
        "bundle's training settings)",
    )


def _given_flags(args: argparse.Namespace) -> set[str]:
    """The Args fields given on the command line (the parser leaves the others unset)."""
    from uavctl.train.dqn import Args

    return {f.name for f in dataclasses.fields(Args) if hasattr(args, f.name)}


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def check_train_args(targs: Any, explicit: set[str] = frozenset()) -> None:  # type: ignore[assignment]
    """Every training setting in range before any work (one line naming flag and value)."""
    if targs.resume:
        # a resume takes the checkpoint's settings; only the episode target may be raised
        if "episodes" in explicit and targs.episodes < 1:
            raise InputError(f"--episodes {targs.episodes}: must be ≥ 1")
        return
    scenario = load_scenario_checked(targs.scenario)
    positive_ints = (
        "episodes", "n_envs", "buffer_size", "batch_size", "target_update_steps",
        "updates_per_instant", "grid_cells", "patch_cells", "torch_threads", "n_step",
    )  # fmt: skip
    for name in positive_ints:
        value = getattr(targs, name)
        if not isinstance(value, int) or value < 1:
            raise InputError(f"{_flag(name)} {value}: must be an integer ≥ 1")
    for name in ("eval_every_episodes", "checkpoint_every_episodes", "epsilon_decay_episodes",
                 "learning_starts", "instants", "eval_instants"):  # fmt: skip
        value = getattr(targs, name)
        if value < 0:
            raise InputError(f"{_flag(name)} {value}: must be ≥ 0")
    if targs.episodes % targs.n_envs:
        lower = targs.episodes - targs.episodes % targs.n_envs
        upper = lower + targs.n_envs
        raise InputError(
            f"--episodes {targs.episodes}: must be a multiple of --n-envs {targs.n_envs} "
            f"(episodes run {targs.n_envs} at a time), e.g. {lower or upper} or {upper}"
        )
    if targs.instants:
        check_instants(targs.instants, scenario)
    if targs.eval_instants:
        check_instants(targs.eval_instants, scenario, "--eval-instants")
    for name in ("learning_rate", "patch_cell_m"):
        value = getattr(targs, name)
        if not value > 0:
            raise InputError(f"{_flag(name)} {value:g}: must be > 0")
    if not 0.0 < targs.gamma <= 1.0:
        raise InputError(f"--gamma {targs.gamma:g}: must be in (0, 1]")
    for name in ("epsilon_start", "epsilon_end"):
        value = getattr(targs, name)
        if not 0.0 <= value <= 1.0:
            raise InputError(f"{_flag(name)} {value:g}: must be in [0, 1]")
    if not targs.max_grad_norm >= 0:
        raise InputError(f"--max-grad-norm {targs.max_grad_norm:g}: must be ≥ 0 (0: off)")
    if any(h < 1 for h in targs.hidden_sizes):
        raise InputError(f"--hidden-sizes {' '.join(map(str, targs.hidden_sizes))}: each ≥ 1")
    from uavctl.netmodel.reward import REWARDS
    from uavctl.policy.observation import known_encodings

    encodings = known_encodings()  # the encoder registry, not a copy of it
    choices = {"loss": ("mse", "huber"), "activation": ("relu", "tanh"),
               "encoding": tuple(encodings), "reward": tuple(REWARDS),
               "device": ("auto", "cpu", "cuda")}  # fmt: skip
    for name, allowed in choices.items():
        value = getattr(targs, name)
        if value not in allowed and not (name == "device" and str(value).startswith("cuda:")):
            raise InputError(f"{_flag(name)} {value}: must be one of {', '.join(allowed)}")
    if targs.encoding_version not in encodings[targs.encoding]:
        known = ", ".join(map(str, encodings[targs.encoding]))
        raise InputError(
            f"--encoding-version {targs.encoding_version}: {targs.encoding} has versions {known}"
        )
    if not 0.0 <= targs.variant_share <= 1.0:
        raise InputError(f"--variant-share {targs.variant_share:g}: must be in [0, 1]")
    for name in ("train_variants", "validation_variants"):
        if getattr(targs, name) < 0:
            raise InputError(f"{_flag(name)} {getattr(targs, name)}: must be ≥ 0")


def main_from_runs(args: argparse.Namespace) -> int:
    from uavctl.policy import BundleError
    from uavctl.train.from_runs import train_from_runs
    from uavctl.train.online import parse_overrides

    try:
        if not args.init or not args.out:
            raise InputError("--from-runs: needs --init BUNDLE and --out DIR")
        for run in args.from_runs:
            if not Path(run).is_dir():
                raise InputError(f"--from-runs {run}: no such run directory")
        from uavctl.policy import load_bundle

        try:
            load_bundle(args.init)
        except BundleError as exc:
            raise InputError(f"--init {args.init}: {exc}") from None
        if args.gradient_steps is not None and args.gradient_steps < 1:
            raise InputError(f"--gradient-steps {args.gradient_steps}: must be ≥ 1")
        try:
            overrides = parse_overrides(args.learn_set)
        except ValueError as exc:
            raise InputError(f"--learn-set: {exc}") from None
        check_output(args.out)
    except InputError as exc:
        return refuse("train", exc)
    try:
        result = train_from_runs(
            args.from_runs,
            args.init,
            args.out,
            gradient_steps=args.gradient_steps,
            overrides=overrides,
            command=["uavctl", *sys.argv[1:]],
        )
    except (BundleError, ValueError, FileNotFoundError) as exc:
        print(f"uavctl train: {exc}", file=sys.stderr)
        return 2
    print(
        f"{result.transitions} flown transitions from {len(args.from_runs)} run(s), "
        f"{result.gradient_steps} gradient steps in {result.wall_s:.1f} s, "
        f"TD loss (last 50) {result.mean_td_loss_last:.4g}\nbundle: {result.out}"
    )
    return 0


def main(args: argparse.Namespace) -> int:
    if args.from_runs:
        return main_from_runs(args)
    from uavctl.scenario import ScenarioError
    from uavctl.train.dqn import args_from_namespace, train

    try:
        given = {a for a in ("out_dir", "run_name") if hasattr(args, a)}
        if args.out is not None and given:
            raise InputError("--out: give either --out DIR or --out-dir/--run-name, not both")
        if args.out is not None:
            args.out_dir, args.run_name = str(args.out.parent), args.out.name
        try:
            targs = args_from_namespace(args)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        check_train_args(targs, explicit=_given_flags(args))
        if targs.resume:
            check_checkpoint(targs.resume, "--resume")
        elif targs.run_name:
            check_output(Path(targs.out_dir) / targs.run_name, "--out")
        if args.bundle_out is not None:
            check_output(args.bundle_out, "--bundle-out")
    except InputError as exc:
        return refuse("train", exc)
    try:
        result = train(targs)
    except (ScenarioError, ValueError, FileNotFoundError) as exc:
        print(f"uavctl train: {exc}", file=sys.stderr)
        return 2
    print(
        f"{result.episodes} episodes in {result.wall_s:.0f} s "
        f"({result.agent_steps / max(result.wall_s, 1e-9):.0f} agent-steps/s); greedy sum rate on "
        f"the evaluation walk (mean channel) {result.final_eval_sum_rate_bps / 1e6:.2f} Mbit/s"
    )
    print(f"checkpoint: {result.checkpoint}")
    if args.bundle_out:
        from uavctl.train.export import export_checkpoint

        out = export_checkpoint(
            result.checkpoint,
            make_output(args.bundle_out, "bundle", "--bundle-out"),
            write_onnx=args.onnx,
            export_command=["(train --bundle-out)"],
        )
        print(f"bundle: {out}")
    return 0
