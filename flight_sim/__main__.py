"""``python -m flight_sim``: the simulator's command line."""

import sys

from flight_sim.cli import run

sys.exit(run())
