"""`uavctl sim`: run simulated vehicles (a thin door into `flight_sim`, which owns them).

uavctl may start flight_sim; flight_sim never imports uavctl. The two meet only over MAVLink.
`--processes P` > 1 runs the same fleet in P flight_sim processes (`uavctl.simfleet`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uavctl.commands._common import check_output, refuse


def configure(parser: argparse.ArgumentParser) -> None:
    from flight_sim.cli import configure as configure_sim

    configure_sim(parser)
    fleet = parser.add_argument_group("a fleet over several processes (uavctl only)")
    fleet.add_argument(
        "--processes",
        type=int,
        default=1,
        metavar="P",
        help="run the vehicles in P flight_sim processes (1..--vehicles; about 16 vehicles per "
        "core keep real time), contiguous blocks with the same ids and ports as in one: vehicle "
        "i (0-based) is system id i+1 on ports BASE+i / BIND+i; the layout and the `uavctl run "
        "--vehicle` URLs are printed before READY (default 1: all in this process)",
    )
    fleet.add_argument(
        "--log-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="with --processes > 1: each process's stderr (start lines, status lines, errors) "
        "goes to DIR/flight_simK.stderr.txt (K = 0..P-1), a new or empty folder (default: a "
        "temporary folder, removed after a clean stop, kept and named when a process fails)",
    )


def main(args: argparse.Namespace) -> int:
    if args.processes == 1 and args.log_dir is None:
        from flight_sim.cli import main as run_sim

        return int(run_sim(args) or 0)
    from flight_sim.cli import build_config
    from uavctl.simfleet import plan_fleet, serve_fleet

    if args.processes == 1:
        return refuse("sim", f"--log-dir {args.log_dir}: only with --processes > 1")
    try:
        check_output(args.log_dir, "--log-dir")
        config = build_config(args)
        plan = plan_fleet(
            config,
            args.processes,
            signing_key=Path(args.signing_key) if args.signing_key else None,
            duration_s=args.duration,
            status_interval_s=args.status_interval,
        )
    except ValueError as exc:  # InputError is one
        return refuse("sim", exc)
    return serve_fleet(plan, args.log_dir)
