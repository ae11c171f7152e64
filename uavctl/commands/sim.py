"""`uavctl sim`: run simulated vehicles (a thin door into `flight_sim`, which owns them).

uavctl may start flight_sim; flight_sim never imports uavctl. The two meet only over MAVLink.
"""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    from flight_sim.cli import configure as configure_sim

    configure_sim(parser)


def main(args: argparse.Namespace) -> int:
    from flight_sim.cli import main as run_sim

    return int(run_sim(args) or 0)
