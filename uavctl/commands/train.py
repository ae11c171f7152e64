"""`uavctl train`: train DQN movement policies (presets `paper`, `dqn-grid`, `dqn-fleet`).

The command line is parsed by tyro from two dataclasses: `uavctl.train.dqn.Args` (one flag per
training setting, `--help` text = the field's docstring) and `TrainCommand` below (where the run
and its bundle go, and the offline fine-tuning on recorded flights). A `--preset` fills only the
settings the command line does not give (`uavctl.train.dqn.preset_defaults`).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import tyro

from uavctl.commands._common import (
    InputError,
    check_checkpoint,
    check_instants,
    check_output,
    load_scenario_checked,
    make_output,
    refuse,
)
from uavctl.train.dqn import Args, given_fields, preset_defaults

PROG = "uavctl train"


@dataclass
class FromRuns:
    """fine-tune offline on recorded flights (uavctl run dirs)"""

    from_runs: Annotated[
        list[str] | None,
        tyro.conf.arg(
            metavar="RUN_DIR [RUN_DIR ...]",
            help_behavior_hint="(default: none, train in simulation)",
        ),
    ] = None
    """learn from these run directories' transitions (needs --init and --out)"""
    init: Annotated[
        str | None,
        tyro.conf.arg(metavar="NAME|DIR", help_behavior_hint="(default: none; required there)"),
    ] = None
    """with --from-runs: the bundle to start from"""
    gradient_steps: Annotated[
        int | None,
        tyro.conf.arg(
            metavar="N",
            help_behavior_hint="(default: 10 × updates_per_instant × transitions per agent)",
        ),
    ] = None
    """gradient steps"""
    learn_set: Annotated[
        list[str],
        tyro.conf.UseAppendAction,
        tyro.conf.arg(
            metavar="KEY=VALUE", help_behavior_hint="(default: the bundle's training settings)"
        ),
    ] = field(default_factory=list)
    """override a learning setting (see `uavctl run --help`), repeatable"""


@dataclass
class TrainCommand:
    """train DQN movement policies (presets paper, dqn-grid, dqn-fleet); a preset fills only
    the settings not given"""

    out: Annotated[
        Path | None,
        tyro.conf.arg(
            metavar="DIR",
            help_behavior_hint="(default: a fresh runs/{scenario}__{preset}__{seed}__{time})",
        ),
    ] = None
    """the run folder, must be new or empty (same as --out-dir PARENT --run-name NAME); with
    --from-runs the fine-tuned bundle folder"""
    bundle_out: Annotated[
        Path | None,
        tyro.conf.arg(
            metavar="DIR",
            help_behavior_hint="(default: no bundle; `uavctl export` makes one later)",
        ),
    ] = None
    """also export the final checkpoint as a policy bundle into DIR, must be new or empty"""
    onnx: Annotated[bool, tyro.conf.FlagCreatePairsOff] = False
    """with --bundle-out: also write ONNX"""
    settings: Annotated[Args, tyro.conf.arg(name="settings"), tyro.conf.OmitArgPrefixes] = field(
        default_factory=Args
    )
    """the training settings, one flag per field of `uavctl.train.dqn.Args`; defaults shown are
    the preset's (`--preset dqn-grid --help` shows dqn-grid's)"""
    runs: Annotated[FromRuns, tyro.conf.arg(name="fine-tune"), tyro.conf.OmitArgPrefixes] = field(
        default_factory=FromRuns
    )
    """fine-tune a bundle offline on recorded flights (`uavctl run` dirs) instead of training in
    simulation"""


def parse_command(argv: Sequence[str]) -> TrainCommand:
    """The command line after `uavctl train`, parsed by tyro from the preset's defaults."""
    raw = list(argv)
    default = TrainCommand(settings=preset_defaults(raw, PROG))
    cmd = tyro.cli(TrainCommand, args=raw, default=default, prog=PROG)
    cmd.settings.command = ["uavctl", "train", *raw]
    return cmd


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def check_train_args(targs: Any, explicit: set[str] = frozenset()) -> None:  # type: ignore[assignment]
    """Every training setting in range before any work (one line naming flag and value)."""
    # `not ≥ 0` refuses NaN too; a resume's budget is the checkpoint's unless given
    if not targs.max_wall_s >= 0 and (not targs.resume or "max_wall_s" in explicit):
        raise InputError(f"--max-wall-s {targs.max_wall_s:g}: must be ≥ 0 (0: no limit)")
    if targs.resume:
        # a resume takes the checkpoint's settings; only the episode target and the run's
        # wall-time budget may be raised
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
    if not targs.hidden_sizes:
        raise InputError("--hidden-sizes: give at least one width")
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


def main_from_runs(runs: FromRuns, out: Path | None, command: list[str]) -> int:
    from uavctl.policy import BundleError
    from uavctl.train.from_runs import train_from_runs
    from uavctl.train.online import parse_overrides

    try:
        if not runs.from_runs:
            raise InputError("--from-runs: give at least one RUN_DIR")
        if not runs.init or not out:
            raise InputError("--from-runs: needs --init BUNDLE and --out DIR")
        for run in runs.from_runs or ():
            if not Path(run).is_dir():
                raise InputError(f"--from-runs {run}: no such run directory")
        from uavctl.policy import load_bundle

        try:
            load_bundle(runs.init)
        except BundleError as exc:
            raise InputError(f"--init {runs.init}: {exc}") from None
        if runs.gradient_steps is not None and runs.gradient_steps < 1:
            raise InputError(f"--gradient-steps {runs.gradient_steps}: must be ≥ 1")
        try:
            overrides = parse_overrides(runs.learn_set)
        except ValueError as exc:
            raise InputError(f"--learn-set: {exc}") from None
        check_output(out)
    except InputError as exc:
        return refuse("train", exc)
    from_runs: list[str | Path] = list(runs.from_runs or ())
    try:
        result = train_from_runs(
            from_runs,
            runs.init,
            out,
            gradient_steps=runs.gradient_steps,
            overrides=overrides,
            command=command,
        )
    except (BundleError, ValueError, FileNotFoundError) as exc:
        print(f"uavctl train: {exc}", file=sys.stderr)
        return 2
    print(
        f"{result.transitions} flown transitions from {len(from_runs)} run(s), "
        f"{result.gradient_steps} gradient steps in {result.wall_s:.1f} s, "
        f"TD loss (last 50) {result.mean_td_loss_last:.4g}\nbundle: {result.out}"
    )
    return 0


def main_argv(argv: list[str]) -> int:
    """`uavctl train ARGV…` (uavctl.cli hands this command its arguments unparsed)."""
    cmd = parse_command(argv)
    if cmd.runs.from_runs is not None:
        return main_from_runs(cmd.runs, cmd.out, cmd.settings.command)
    from uavctl.scenario import ScenarioError
    from uavctl.train import dqn  # dqn.train looked up at call time (tests replace it)

    targs = cmd.settings
    given = given_fields(argv)
    try:
        if cmd.out is not None and targs.resume:  # the other settings: `dqn.resumed_args`
            raise InputError(
                f"--out {cmd.out} with --resume {targs.resume}: a resume continues in the "
                "checkpoint's run folder"
            )
        if cmd.out is not None and given & {"out_dir", "run_name"}:
            raise InputError("--out: give either --out DIR or --out-dir/--run-name, not both")
        if cmd.out is not None:
            targs.out_dir, targs.run_name = str(cmd.out.parent), cmd.out.name
        check_train_args(targs, explicit=given)
        if targs.resume:
            check_checkpoint(targs.resume, "--resume")
        elif targs.run_name:
            check_output(Path(targs.out_dir) / targs.run_name, "--out")
        if cmd.bundle_out is not None:
            check_output(cmd.bundle_out, "--bundle-out")
    except InputError as exc:
        return refuse("train", exc)
    try:
        result = dqn.train(targs)
    except (ScenarioError, ValueError, FileNotFoundError) as exc:
        print(f"uavctl train: {exc}", file=sys.stderr)
        return 2
    print(
        f"{result.episodes} episodes in {result.wall_s:.0f} s "
        f"({result.agent_steps / max(result.wall_s, 1e-9):.0f} agent-steps/s); greedy sum rate on "
        f"the evaluation walk (mean channel) {result.final_eval_sum_rate_bps / 1e6:.2f} Mbit/s"
    )
    print(f"checkpoint: {result.checkpoint}")
    if result.stopped_on == dqn.STOPPED_ON_WALL:
        # the run's budget (a resume's flags alone do not say it): its args.json
        run_max_wall_s = json.loads((result.run_dir / "args.json").read_text())["max_wall_s"]
        print(
            f"stopped on the wall-time budget (--max-wall-s {run_max_wall_s:.10g}) before the "
            f"episode target; `uavctl train --resume {result.checkpoint} --max-wall-s S` with a "
            "larger S (or 0: no limit) continues"
        )
    if cmd.bundle_out:
        from uavctl.train.export import export_checkpoint

        out = export_checkpoint(
            result.checkpoint,
            make_output(cmd.bundle_out, "bundle", "--bundle-out"),
            write_onnx=cmd.onnx,
            export_command=["(train --bundle-out)"],
        )
        print(f"bundle: {out}")
    return 0
