"""`uavctl export CHECKPOINT [--out DIR] [--format onnx]`: checkpoint → policy bundle."""

from __future__ import annotations

import argparse
import sys

from uavctl.commands._common import (
    InputError,
    add_out,
    check_checkpoint,
    check_output,
    make_output,
    refuse,
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="training checkpoint (runs/<run>/checkpoint.pt)")
    add_out(parser, "export", "bundle folder to write, e.g. policies/NAME")
    parser.add_argument(
        "--format",
        choices=["safetensors", "onnx"],
        default="safetensors",
        help="safetensors weights always; `onnx` adds policy.onnx for controllers without torch "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--evaluate",
        type=int,
        nargs="*",
        metavar="SEED",
        default=None,
        help="evaluate the bundle (with fixed and k-means) on these eval seeds and record the "
        "sum rates in policy.json (no seeds: the scenario's) (default: not evaluated)",
    )
    parser.add_argument(
        "--instants",
        type=int,
        default=None,
        metavar="N",
        help="with --evaluate: horizon in instants (default: the scenario's T)",
    )


def main(args: argparse.Namespace) -> int:
    from uavctl.train.export import export_checkpoint

    command = ["uavctl", "export", *sys.argv[2:]]
    try:
        check_checkpoint(args.checkpoint)
        if args.instants is not None and args.evaluate is None:
            raise InputError("--instants: needs --evaluate")
        if args.instants is not None and args.instants < 1:
            raise InputError(f"--instants {args.instants}: must be ≥ 1")
        check_output(args.out)
        target = make_output(args.out, "export")
    except InputError as exc:
        return refuse("export", exc)
    try:
        out = export_checkpoint(
            args.checkpoint, target, write_onnx=args.format == "onnx", export_command=command
        )
        if args.evaluate is not None:
            from uavctl.train.evaluate import record_results

            record_results(out, args.evaluate or None, args.instants)
    except (ValueError, FileNotFoundError) as exc:
        print(f"uavctl export: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0
