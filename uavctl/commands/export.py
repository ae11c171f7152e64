"""`uavctl export CHECKPOINT --out policies/NAME [--format onnx]`: checkpoint → policy bundle."""

from __future__ import annotations

import argparse
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="training checkpoint (runs/<run>/checkpoint.pt)")
    parser.add_argument("--out", required=True, help="bundle directory to write (policies/NAME)")
    parser.add_argument(
        "--format",
        choices=["safetensors", "onnx"],
        default="safetensors",
        help="safetensors weights always; `onnx` adds policy.onnx for controllers without torch",
    )
    parser.add_argument(
        "--evaluate",
        type=int,
        nargs="*",
        metavar="SEED",
        default=None,
        help="evaluate the bundle (with fixed and k-means) on these eval seeds and record the "
        "sum rates in policy.json (no seeds: the scenario's)",
    )
    parser.add_argument(
        "--instants", type=int, default=None, help="with --evaluate: horizon (default: T)"
    )


def main(args: argparse.Namespace) -> int:
    from uavctl.train.export import export_checkpoint

    command = ["uavctl", "export", *sys.argv[2:]]
    try:
        out = export_checkpoint(
            args.checkpoint, args.out, write_onnx=args.format == "onnx", export_command=command
        )
        if args.evaluate is not None:
            from uavctl.train.evaluate import record_results

            record_results(out, args.evaluate or None, args.instants)
    except (ValueError, FileNotFoundError) as exc:
        print(f"uavctl export: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0
