"""`uavctl demo`: the main job on embedded defaults.

Starts `python -m flight_sim` with the paper scenario's vehicles at their launch points (homes from
the scenario origin + launch_xy_m, exact WGS-84), runs the controller with the shipped `dqn-crowd`
(kmeans when no bundle is shipped, saying so) for a short horizon, stops the simulator and prints
where the run directory and its plots are.
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from uavctl.commands._common import (
    PLANNER_HELP,
    InputError,
    add_out,
    add_scenario,
    check_instants,
    check_planners,
    check_positive,
    load_scenario_checked,
    make_output,
    refuse,
)

if TYPE_CHECKING:
    from uavctl.scenario import Scenario

DEFAULT_SCENARIO = "paper"  # shipped, found wherever uavctl is installed (uavctl.resources)
# the best shipped policy on the paper walks and on held-out crowd motions (docs/dqn.md)
DEFAULT_POLICY = "dqn-crowd"
DEFAULT_INSTANTS = 30
DEFAULT_SPEED = 20.0  # sim s per wall s: 4 vehicles run ≈ 65× on a loaded 2-core machine
# Failsafe timeouts are sim seconds: at 20× the 1 Hz wall GCS heartbeat is 20 sim s apart and the
# 20 Hz wall setpoint stream 1 sim s apart, so both are raised well above those gaps.
GCS_TIMEOUT_PER_SPEED_S = 6.0
OFFBOARD_TIMEOUT_PER_SPEED_S = 1.5
MIN_GCS_TIMEOUT_S = 5.0
MIN_OFFBOARD_TIMEOUT_S = 1.0
READY_TIMEOUT_S = 60.0
SIM_STOP_TIMEOUT_S = 10.0
SIM_DURATION_S = 100_000.0  # sim s; the demo stops it itself


def free_consecutive_udp_ports(count: int, host: str = "127.0.0.1") -> int:
    """A base port such that base..base+count−1 are free on `host` right now."""
    for _ in range(100):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind((host, 0))
            base = int(probe.getsockname()[1])
        if base + count > 65535:
            continue
        socks: list[socket.socket] = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no {count} consecutive free UDP ports on {host}")


def launch_homes(scenario: str | Path | Scenario) -> list[tuple[float, float, float]]:
    """Geodetic (lat_deg, lon_deg, alt_m) of every UAV's launch point (ground, scenario z = 0)."""
    from uavctl.mavlink import ScenarioFrame
    from uavctl.scenario import Scenario, load_scenario

    s = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    frame = ScenarioFrame(s.origin.latitude_deg, s.origin.longitude_deg, s.origin.altitude_m)
    return [frame.xy_to_geodetic(float(x), float(y), 0.0) for x, y in s.launch_xy_m]


def flight_sim_command(
    homes: Sequence[tuple[float, float, float]],
    base_port: int,
    *,
    speed: float,
    flavour: str = "px4",
    airborne_alt_m: float | None = None,
    signing_key: Path | None = None,
    extra: Sequence[str] = (),
) -> list[str]:
    cmd = [sys.executable, "-m", "flight_sim", "--vehicles", str(len(homes))]
    cmd += ["--speed", f"{speed:g}", "--flavour", flavour, "--base-port", str(base_port)]
    cmd += ["--bind-port", "0", "--status-interval", "0", "--duration", f"{SIM_DURATION_S:g}"]
    cmd += ["--gcs-timeout-s", f"{max(MIN_GCS_TIMEOUT_S, GCS_TIMEOUT_PER_SPEED_S * speed):g}"]
    cmd += [
        "--offboard-timeout-s",
        f"{max(MIN_OFFBOARD_TIMEOUT_S, OFFBOARD_TIMEOUT_PER_SPEED_S * speed):g}",
    ]
    for lat, lon, alt in homes:
        cmd += ["--home", f"{lat:.9f},{lon:.9f},{alt:.3f}"]
    if airborne_alt_m is not None:
        cmd += ["--airborne-alt", f"{airborne_alt_m:g}"]
    if signing_key is not None:
        cmd += ["--signing-key", str(signing_key)]
    return [*cmd, *extra]


@contextmanager
def running_flight_sim(cmd: Sequence[str], stderr_path: Path) -> Iterator[subprocess.Popen[str]]:
    """Start flight_sim, wait for READY, and always stop it (SIGTERM, then kill)."""
    stderr_path.parent.mkdir(parents=True, exist_ok=True)
    with open(stderr_path, "w") as err:
        proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            deadline = time.monotonic() + READY_TIMEOUT_S
            line = ""
            while time.monotonic() < deadline and proc.poll() is None:
                ready, _, _ = select.select([proc.stdout], [], [], 0.5)
                if ready:
                    assert proc.stdout is not None
                    line = proc.stdout.readline().strip()
                    break
            if line != "READY":
                raise RuntimeError(
                    f"flight_sim did not print READY (exit {proc.poll()}); see {stderr_path}"
                )
            yield proc
        finally:
            stop_process(proc)


def stop_process(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=SIM_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=SIM_STOP_TIMEOUT_S)


def configure(parser: argparse.ArgumentParser) -> None:
    add_scenario(parser, DEFAULT_SCENARIO)
    parser.add_argument(
        "--planner",
        default=None,
        metavar="SPEC",
        help=f"the planner flown: {PLANNER_HELP} (default: dqn:{DEFAULT_POLICY} when this "
        "installation ships it, else kmeans)",
    )
    parser.add_argument(
        "--instants",
        type=int,
        default=DEFAULT_INSTANTS,
        metavar="N",
        help="horizon in instants, 1 … the scenario's T",
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=DEFAULT_SPEED,
        metavar="X",
        help="simulation speed, sim seconds per wall-clock second",
    )
    add_out(parser, "demo", "run directory")
    parser.add_argument("--no-live", action="store_true", help="no live progress view")


def main(args: argparse.Namespace) -> int:
    from uavctl.controller import RunConfig, run_controller
    from uavctl.plotting import plot_run
    from uavctl.plotting.animation import AnimationError, animate_run
    from uavctl.recording import load_run
    from uavctl.replay import ReplayError
    from uavctl.resources import shipped_policy

    planner = args.planner
    try:
        scenario = load_scenario_checked(args.scenario)
        check_instants(args.instants, scenario)
        check_positive(args.speed, "--speed")
        if planner is None:
            if shipped_policy(DEFAULT_POLICY) is not None:
                planner = f"dqn:{DEFAULT_POLICY}"
            else:
                planner = "kmeans"
                print(f"uavctl demo: no shipped policy {DEFAULT_POLICY}; flying kmeans")
        check_planners([planner], scenario)
        out = make_output(args.out, "demo")
    except InputError as exc:
        return refuse("demo", exc)
    homes = launch_homes(scenario)
    base = free_consecutive_udp_ports(len(homes))
    cmd = flight_sim_command(homes, base, speed=args.speed)
    print(
        f"uavctl demo: {len(homes)} JSBSim vehicles at {args.speed:g}× on 127.0.0.1:{base}+, "
        f"planner {planner}, {args.instants} instants → {out}"
    )
    started = time.monotonic()
    with running_flight_sim(cmd, out / "flight_sim.stderr.txt"):
        config = RunConfig(
            scenario_path=scenario.path if scenario.path is not None else Path(args.scenario),
            planner_spec=planner,
            vehicles=[f"udpin:127.0.0.1:{base + k}" for k in range(len(homes))],
            out_dir=out,
            instants=args.instants,
            live=not args.no_live,
            extra_metadata={"demo": {"sim_speed": args.speed, "flight_sim_cmd": cmd}},
        )
        result = run_controller(config)
    plots = plot_run(load_run(out))
    try:
        video = animate_run(out)
        plots.append(video.path)
        print(
            f"uavctl demo: animation of {video.frames} instants drawn in {video.render_s:.1f} s "
            f"+ {video.encode_s:.1f} s set-up and encoding ({video.writer.split()[0]})"
        )
    except (AnimationError, ReplayError, OSError) as exc:  # the flight itself is kept
        print(f"uavctl demo: no animation: {exc}", file=sys.stderr)
    s = result.summary
    mean = s["mean_sum_rate_bps"]
    print(
        f"uavctl demo: {s['instants_completed']}/{s['instants_requested']} instants in "
        f"{time.monotonic() - started:.0f} s wall, mean sum rate "
        f"{'n/a' if mean is None else f'{mean / 1e9:.3f} Gbit/s'} (reported positions)"
    )
    print(f"run directory: {out}{os.sep}")
    for p in plots:
        print(f"plot: {p}")
    return 0 if s["completed"] else 1
