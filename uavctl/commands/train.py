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


def main(args: argparse.Namespace) -> int:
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
