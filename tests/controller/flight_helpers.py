"""Helpers for the controller tests: a real flight_sim subprocess and a `uavctl run` subprocess."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

from uavctl.simlaunch import (
    flight_sim_command,
    free_consecutive_udp_ports,
    launch_homes,
    running_flight_sim,
)

E2E_SCENARIO = Path(__file__).parent / "e2e.toml"
SIM_SPEED = 8.0  # modest: the test machine is shared with training runs
RUN_TIMEOUT_S = 240.0  # wall, generous for a loaded machine

needs_flight_sim = pytest.mark.skipif(
    importlib.util.find_spec("flight_sim.cli") is None
    or importlib.util.find_spec("jsbsim") is None,
    reason="flight_sim / jsbsim not available",
)


@dataclass
class Sim:
    base_port: int
    cmd: list[str]
    proc: subprocess.Popen[str]

    @property
    def urls(self) -> list[str]:
        n = int(self.cmd[self.cmd.index("--vehicles") + 1])
        return [f"udpin:127.0.0.1:{self.base_port + k}" for k in range(n)]


@contextmanager
def sim(
    tmp_path: Path, *, scenario: Path = E2E_SCENARIO, speed: float = SIM_SPEED, **kwargs: object
) -> Iterator[Sim]:
    homes = launch_homes(scenario)
    base = free_consecutive_udp_ports(len(homes))
    cmd = flight_sim_command(homes, base, speed=speed, **kwargs)  # type: ignore[arg-type]
    with running_flight_sim(cmd, tmp_path / "flight_sim.err") as proc:
        yield Sim(base, cmd, proc)


def run_args(
    urls: Sequence[str], out: Path, *extra: str, planner: str = "kmeans", instants: int = 5
) -> list[str]:
    cmd = [sys.executable, "-m", "uavctl", "run", "--scenario", str(E2E_SCENARIO)]
    cmd += ["--planner", planner, "--instants", str(instants), "--out", str(out), "--no-live"]
    for url in urls:
        cmd += ["--vehicle", url]
    return [*cmd, *extra]
