"""`uavctl train`: train DQN movement policies (the paper's preset or `dqn-grid`)."""

from __future__ import annotations

import argparse
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    from uavctl.train.dqn import add_arguments  # stdlib-only at import: torch loads in train()

    add_arguments(parser)
    parser.add_argument(
        "--bundle-out",
        default=None,
        metavar="DIR",
        help="also export the final checkpoint as a policy bundle into DIR (e.g. policies/NAME)",
    )
    parser.add_argument("--onnx", action="store_true", help="with --bundle-out: also write ONNX")
    runs = parser.add_argument_group("fine-tune offline on recorded flights (uavctl run dirs)")
    runs.add_argument(
        "--from-runs",
        nargs="+",
        default=None,
        metavar="RUN_DIR",
        help="learn from these run directories' transitions (needs --init and --out)",
    )
    runs.add_argument("--init", default=None, metavar="BUNDLE", help="bundle to start from")
    runs.add_argument("--out", default=None, metavar="DIR", help="fine-tuned bundle directory")
    runs.add_argument(
        "--gradient-steps",
        type=int,
        default=None,
        help="gradient steps (default: 10 × updates_per_instant × transitions per agent)",
    )
    runs.add_argument(
        "--learn-set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="override a learning setting (see `uavctl run --help`), repeatable",
    )


def main_from_runs(args: argparse.Namespace) -> int:
    from uavctl.policy import BundleError
    from uavctl.train.from_runs import train_from_runs
    from uavctl.train.online import parse_overrides

    if not args.init or not args.out:
        print("uavctl train: --from-runs needs --init BUNDLE and --out DIR", file=sys.stderr)
        return 2
    try:
        result = train_from_runs(
            args.from_runs,
            args.init,
            args.out,
            gradient_steps=args.gradient_steps,
            overrides=parse_overrides(args.learn_set),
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
        targs = args_from_namespace(args)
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
            args.bundle_out,
            write_onnx=args.onnx,
            export_command=["(train --bundle-out)"],
        )
        print(f"bundle: {out}")
    return 0
