"""`uavctl sim --processes P`: one fleet of simulated vehicles served by P flight_sim processes.

The fleet is what `uavctl sim --vehicles N` with the same options would run in one process:
the same homes (`flight_sim.runner.vehicle_homes` over the whole fleet, so a grid around one
`--home` does not restart in every process), the same failsafe timeouts, seeds and ports. It is
cut by `uavctl.simlaunch.fleet_layout` (vehicle i = system id i + 1, telemetry to BASE + i,
listening on BIND + i, whichever process runs it) and started and stopped by `running_fleet`.

Printed on stdout once every process is READY: one line per process (its vehicles, system ids
and ports), the `uavctl run --vehicle` URLs in fleet order, then `READY` (as flight_sim itself
prints, so a parent waits for the same line). SIGINT / SIGTERM stop every process (SIGTERM, then
kill after `SIM_STOP_TIMEOUT_S`) and exit 0; a process that fails stops the others and exits 1
with its stderr's last lines.
"""

from __future__ import annotations

import dataclasses
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, TextIO

from uavctl.simlaunch import FleetLayout, fleet_commands, fleet_layout, running_fleet

if TYPE_CHECKING:
    from flight_sim.runner import SimConfig

POLL_S = 0.2  # wall s between checks that every process is still running
STDERR_TAIL_LINES = 8


@dataclass(frozen=True)
class FleetPlan:
    """What `serve_fleet` starts: the layout and one flight_sim command line per process."""

    layout: FleetLayout
    commands: list[list[str]]
    bind_port: int  # listen port of vehicle 0 (vehicle i: + i); 0 = ephemeral

    def describe(self, pids: Sequence[int] | None = None) -> list[str]:
        """One line per process (vehicles, system ids, ports, pid), then the controller's URLs."""
        lines = []
        for text, proc in zip(self.layout.describe(), self.layout.processes, strict=True):
            if self.bind_port:
                first = self.bind_port + proc.first
                text += f", listening on {first}..{first + proc.count - 1}"
            if pids is not None:
                text += f", pid {pids[proc.index]}"
            lines.append(text)
        urls = " ".join(f"--vehicle {url}" for url in self.layout.vehicle_urls())
        lines.append(f"uavctl run {urls}")
        return lines


class _StopRequested(BaseException):
    """SIGINT / SIGTERM: leave every context so that all processes are stopped."""


def plan_fleet(
    config: SimConfig,
    n_processes: int,
    *,
    signing_key: Path | None,
    duration_s: float | None,
    status_interval_s: float,
) -> FleetPlan:
    """The fleet of `config` (parsed `uavctl sim` options, validated by flight_sim) over
    `n_processes` processes. ValueError names the option and value that do not fit a split."""
    from flight_sim.params import GCS_LOSS_ACTIONS
    from flight_sim.runner import failsafe_timeouts_s, vehicle_homes

    n = config.vehicles
    if not 1 <= n_processes <= n:
        raise ValueError(
            f"--processes {n_processes}: must be 1..--vehicles ({n}); every process runs at "
            "least one vehicle"
        )
    if config.first_system_id != 1:
        raise ValueError(
            f"--first-system-id {config.first_system_id}: not with --processes {n_processes} "
            "(the fleet is numbered 1..N across its processes)"
        )
    if config.base_port == 0:
        raise ValueError(
            f"--base-port 0: not with --processes {n_processes} (the layout gives vehicle i the "
            "controller port BASE + i)"
        )
    if config.bind_port and config.bind_port + n - 1 > 65535:
        raise ValueError(f"--bind-port {config.bind_port}: ports up to {config.bind_port + n - 1}")
    try:
        layout = fleet_layout(n, n_processes, base_port=config.base_port)
    except ValueError as exc:
        raise ValueError(f"--base-port {config.base_port}: {exc}") from None
    # The controller listens where the vehicles send to.
    layout = dataclasses.replace(layout, host=config.target_host)
    homes = [(h.lat_deg, h.lon_deg, h.alt_m) for h in vehicle_homes(config)]
    loss_action = next(k for k, v in GCS_LOSS_ACTIONS.items() if v == config.gcs_loss_action)
    # Options every process shares; `--X=value` so that a negative number is not an option.
    shared = [
        f"--target-host={config.target_host}",
        f"--wind={config.wind.north_mps!r},{config.wind.east_mps!r}",
        f"--turbulence={config.wind.turbulence_severity}",
        f"--gcs-loss-action={loss_action}",
        f"--takeoff-alt={config.takeoff_alt_m!r}",
        f"--seed={config.seed}",  # turbulence seeds follow the system id, fleet-wide
    ]
    if config.fence_origin is not None and config.fence_size_m is not None:
        shared.append("--fence-origin={!r},{!r}".format(*config.fence_origin))
        shared.append("--fence-size-m={!r},{!r}".format(*config.fence_size_m))
    if config.alt_band_m is not None:
        shared.append("--alt-band={!r},{!r}".format(*config.alt_band_m))
    commands = fleet_commands(
        layout,
        homes,
        speed=config.speed,
        flavour=config.flavour.value,
        airborne_alt_m=config.airborne_alt_m,
        signing_key=signing_key,
        bind_port=config.bind_port,
        gcs_port=config.gcs_port,
        gcs_port_per_vehicle=config.gcs_port_per_vehicle,
        # flight_sim's own defaults (wall seconds × speed) or the given ones, as in one process
        failsafe_timeouts_s=failsafe_timeouts_s(config),
        duration_s=duration_s,
        status_interval_s=status_interval_s,
        extra=shared,
    )
    return FleetPlan(layout=layout, commands=commands, bind_port=config.bind_port)


@contextmanager
def _stop_on_signals() -> Iterator[None]:
    """SIGINT / SIGTERM raise `_StopRequested` once; later ones are ignored so that stopping
    the processes is not cut short."""
    stopping = False

    def handler(signum: int, frame: FrameType | None) -> None:
        nonlocal stopping
        if not stopping:
            stopping = True
            raise _StopRequested

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _tail(path: Path, lines: int = STDERR_TAIL_LINES) -> list[str]:
    try:
        return path.read_text(errors="replace").splitlines()[-lines:]
    except OSError:
        return []


def serve_fleet(
    plan: FleetPlan, log_dir: Path | None, out: TextIO = sys.stdout, err: TextIO = sys.stderr
) -> int:
    """Start every process, print the layout and READY, and run until a signal (exit 0), until
    every process has ended by itself (`--duration`; 0 if all exited 0) or one fails (1).

    Each process's stderr goes to LOG_DIR/flight_sim{p}.stderr.txt; without `log_dir`, to a
    temporary folder that is removed when all went well and kept (and named) when not."""
    keep = log_dir is not None
    folder = log_dir if log_dir is not None else Path(tempfile.mkdtemp(prefix="uavctl-sim-"))
    folder.mkdir(parents=True, exist_ok=True)
    status = 1
    try:
        with _stop_on_signals():
            try:
                status = _serve(plan, folder, out, err)
            except _StopRequested:
                status = 0
    finally:
        if status != 0 and not keep:
            print(f"uavctl sim: flight_sim logs kept in {folder}", file=err)
        elif not keep:
            shutil.rmtree(folder, ignore_errors=True)
    return status


def _serve(plan: FleetPlan, folder: Path, out: TextIO, err: TextIO) -> int:
    def log(p: int) -> Path:
        return folder / f"flight_sim{p}.stderr.txt"

    try:
        with running_fleet(plan.commands, folder) as procs:
            for line in plan.describe([proc.pid for proc in procs]):
                print(line, file=out)
            print("READY", file=out, flush=True)
            while True:
                codes = [proc.poll() for proc in procs]
                failed = [p for p, code in enumerate(codes) if code not in (None, 0)]
                if failed:
                    for p in failed:
                        proc_info = plan.layout.describe()[p]
                        print(f"uavctl sim: {proc_info}: exited with {codes[p]}", file=err)
                        for text in _tail(log(p)):
                            print(f"  {text}", file=err)
                    return 1  # leaving the context stops the others
                if all(code == 0 for code in codes):
                    return 0  # every process reached --duration
                time.sleep(POLL_S)
    except RuntimeError as exc:  # a process did not print READY
        print(f"uavctl sim: {exc}", file=err)
        for p in range(len(plan.commands)):
            for text in _tail(log(p)):
                print(f"  flight_sim {p}: {text}", file=err)
        return 1
