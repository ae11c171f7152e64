"""Command line of the simulator: ``uavctl sim ...`` and ``python -m flight_sim ...``."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading

from flight_sim.flavours import PROFILES, Flavour


def _numbers(option: str, text: str, count: int, names: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{option} {text!r}: expected {names}")
    return values


def _lat_lon_ok(option: str, text: str, lat_deg: float, lon_deg: float) -> None:
    if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
        raise argparse.ArgumentTypeError(
            f"{option} {text!r}: latitude must be in [-90, 90] and longitude in [-180, 180]"
        )


def _home(text: str):
    from flight_sim.vehicle import Geodetic

    lat_deg, lon_deg, alt_m = _numbers("--home", text, 3, "LAT,LON,ALT (degrees, degrees, m AMSL)")
    _lat_lon_ok("--home", text, lat_deg, lon_deg)
    return Geodetic(lat_deg, lon_deg, alt_m)


def _lat_lon(text: str) -> tuple[float, float]:
    lat_deg, lon_deg = _numbers("--fence-origin", text, 2, "LAT,LON (degrees)")
    _lat_lon_ok("--fence-origin", text, lat_deg, lon_deg)
    return lat_deg, lon_deg


def _pair(option: str, names: str, positive: bool = False, ordered: bool = False):
    def parse(text: str) -> tuple[float, float]:
        a, b = _numbers(option, text, 2, names)
        if positive and (a <= 0 or b <= 0):
            raise argparse.ArgumentTypeError(f"{option} {text!r}: both must be positive")
        if ordered and a >= b:
            raise argparse.ArgumentTypeError(f"{option} {text!r}: MIN must be below MAX")
        return a, b

    return parse


def _bounded(option: str, kind: type, low: float, high: float):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} {text!r}: not a number") from None
        if not (low <= value <= high) or (kind is float and not math.isfinite(value)):
            raise argparse.ArgumentTypeError(f"{option} {text!r}: must be in [{low}, {high}]")
        return value

    return parse


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the simulator's options to ``parser``."""
    parser.description = (
        "Simulate N JSBSim F450 quadcopters, each a MAVLink 2 vehicle on UDP (PX4 SITL ports)."
    )
    add = parser.add_argument
    add(
        "--vehicles",
        type=_bounded("--vehicles", int, 1, 250),
        default=1,
        help="number of vehicles; system ids 1..N (see --first-system-id) (default 1)",
    )
    add(
        "--first-system-id",
        type=_bounded("--first-system-id", int, 1, 255),
        default=1,
        metavar="ID",
        help="system id of the first vehicle; vehicle k gets ID+k-1 (a fleet split over "
        "several processes gives each its block) (default 1)",
    )
    add(
        "--speed",
        type=_bounded("--speed", float, 0.0, 10000.0),
        default=1.0,
        help="sim seconds per wall second; 0 = as fast as possible (default 1)",
    )
    add(
        "--home",
        type=_home,
        action="append",
        metavar="LAT,LON,ALT",
        help="home (ground) position, AMSL metres; once (vehicles on a grid around it, see "
        "--spacing-m) or once per vehicle (default 47.397742,8.545594,488)",
    )
    add(
        "--spacing-m",
        type=_bounded("--spacing-m", float, 0.5, 10000.0),
        default=10.0,
        help="grid spacing of vehicles sharing one --home (default 10)",
    )
    add(
        "--airborne-alt",
        type=_bounded("--airborne-alt", float, 0.0, 5000.0),
        metavar="M",
        help="start airborne, armed and holding this many metres above home (default: on the "
        "ground, disarmed)",
    )
    add(
        "--wind",
        type=_pair("--wind", "N,E (m/s the wind blows towards)"),
        metavar="N,E",
        help="steady wind, m/s towards north and east (default 0,0)",
    )
    add(
        "--turbulence",
        type=_bounded("--turbulence", int, 0, 7),
        default=0,
        help="MIL-spec turbulence severity 0..7 (default 0 = off); seeded per vehicle",
    )
    add(
        "--flavour",
        choices=[f.value for f in Flavour],
        default=Flavour.PX4.value,
        help="the autopilot whose MAVLink conventions the vehicles follow, with the mode that "
        "flies setpoints: "
        + ", ".join(f"{f.value} ({PROFILES[f].tracking_mode.name})" for f in Flavour)
        + " (default px4)",
    )
    add(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing key file: 64 hex characters or 32 raw bytes (default: unsigned)",
    )
    add("--target-host", default="127.0.0.1", help="where telemetry goes (default 127.0.0.1)")
    add(
        "--base-port",
        type=_bounded("--base-port", int, 0, 65535),
        default=14540,
        help="vehicle k sends to BASE+k-1 (default 14540, PX4 offboard); 0 = only to senders",
    )
    add(
        "--bind-port",
        type=_bounded("--bind-port", int, 0, 65535),
        default=14580,
        help="vehicle k listens on BIND+k-1 (default 14580); 0 = ephemeral",
    )
    add(
        "--gcs-port",
        type=_bounded("--gcs-port", int, 1, 65535),
        help="also stream every vehicle to this port, for a ground station watching or flying "
        "alongside the controller (e.g. 14550: QGroundControl, MAVProxy udpin) (default: none)",
    )
    add(
        "--gcs-port-per-vehicle",
        action="store_true",
        help="with --gcs-port P: vehicle k streams to P+k-1 instead (one ground-station link per "
        "vehicle, e.g. one MAVProxy each)",
    )
    add(
        "--fence-origin",
        type=_lat_lon,
        metavar="LAT,LON",
        help="south-west corner of the geofence box (default: no geofence)",
    )
    add(
        "--fence-size-m",
        type=_pair("--fence-size-m", "EAST,NORTH (metres)", positive=True),
        metavar="EAST,NORTH",
        help="size of the geofence box (with --fence-origin) (default: none)",
    )
    add(
        "--alt-band",
        type=_pair("--alt-band", "MIN,MAX (metres above home)", ordered=True),
        metavar="MIN,MAX",
        help="allowed altitude band above home for targets (default: any altitude)",
    )
    add(
        "--duration",
        type=_bounded("--duration", float, 0.0, 1e9),
        metavar="SIM_SECONDS",
        help="stop after this many sim seconds (default: run until SIGINT/SIGTERM)",
    )
    add(
        "--offboard-timeout-s",
        type=_bounded("--offboard-timeout-s", float, 0.1, 100000.0),
        help="sim seconds without setpoints before OFFBOARD falls back to hold (default: 1 wall "
        "second, i.e. 1 x --speed sim seconds)",
    )
    add(
        "--gcs-timeout-s",
        type=_bounded("--gcs-timeout-s", float, 0.5, 100000.0),
        help="sim seconds without a GCS/controller heartbeat before the loss action (default: 5 "
        "wall seconds, i.e. 5 x --speed sim seconds)",
    )
    add(
        "--gcs-loss-action",
        choices=["none", "hold", "rtl", "land"],
        default="hold",
        help="what to do when the GCS heartbeat is lost (default hold)",
    )
    add(
        "--takeoff-alt",
        type=_bounded("--takeoff-alt", float, 0.5, 1000.0),
        default=2.5,
        help="take-off height when NAV_TAKEOFF gives none (PX4 MIS_TAKEOFF_ALT, default 2.5)",
    )
    add(
        "--seed",
        type=int,
        default=1,
        help="turbulence seed of system id 1; system id s gets SEED+s-1 (default 1)",
    )
    add(
        "--status-interval",
        type=_bounded("--status-interval", float, 0.0, 3600.0),
        default=5.0,
        help="wall seconds between status lines on stderr; 0 = none (default 5)",
    )


def build_config(args: argparse.Namespace):
    """A SimConfig from parsed options; ValueError names the option and value at fault."""
    from flight_sim.link import load_signing_key
    from flight_sim.params import GCS_LOSS_ACTIONS
    from flight_sim.runner import SimConfig
    from flight_sim.vehicle import Geodetic, Wind

    if args.gcs_port_per_vehicle and args.gcs_port is None:
        raise ValueError("--gcs-port-per-vehicle needs --gcs-port")
    if (args.fence_origin is None) != (args.fence_size_m is None):
        raise ValueError("--fence-origin and --fence-size-m go together")
    homes = args.home or [Geodetic(47.397742, 8.545594, 488.0)]
    if len(homes) not in (1, args.vehicles):
        raise ValueError(
            f"--home given {len(homes)} times for --vehicles {args.vehicles}: give it once or "
            "once per vehicle"
        )
    wind_n, wind_e = args.wind or (0.0, 0.0)
    key = None
    if args.signing_key:
        try:
            key = load_signing_key(args.signing_key)
        except OSError as exc:
            raise ValueError(f"--signing-key {args.signing_key!r}: {exc.strerror}") from exc
    return SimConfig(
        vehicles=args.vehicles,
        speed=args.speed,
        homes=homes,
        spacing_m=args.spacing_m,
        airborne_alt_m=args.airborne_alt or None,
        wind=Wind(
            north_mps=wind_n,
            east_mps=wind_e,
            turbulence_severity=args.turbulence,
            turbulence_wind_at_20ft_mps=max(math.hypot(wind_n, wind_e), 5.0),
        ),
        flavour=Flavour(args.flavour),
        signing_key=key,
        target_host=args.target_host,
        base_port=args.base_port,
        bind_port=args.bind_port,
        gcs_port=args.gcs_port,
        gcs_port_per_vehicle=args.gcs_port_per_vehicle,
        fence_origin=args.fence_origin,
        fence_size_m=args.fence_size_m,
        alt_band_m=args.alt_band,
        offboard_timeout_s=args.offboard_timeout_s,
        gcs_timeout_s=args.gcs_timeout_s,
        gcs_loss_action=GCS_LOSS_ACTIONS[args.gcs_loss_action],
        takeoff_alt_m=args.takeoff_alt,
        seed=args.seed,
        first_system_id=args.first_system_id,
    )


def main(args: argparse.Namespace) -> int:
    """Run the simulator until --duration or SIGINT/SIGTERM. Returns the exit status."""
    from flight_sim.runner import Runner, describe_failsafes

    try:
        config = build_config(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def request_stop(signum: int, frame: object) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            runner = Runner(config)
        except (OSError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        with runner:
            ports = ", ".join(f"{v.system_id}@{v.address[1]}" for v in runner.vehicles)
            print(
                f"flight_sim: {config.vehicles} vehicle(s), {config.flavour.value}, "
                f"speed {config.speed:g}, listening sysid@port {ports}",
                file=sys.stderr,
            )
            if config.gcs_port:
                last = config.gcs_port + (config.vehicles - 1 if config.gcs_port_per_vehicle else 0)
                where = f"{config.gcs_port}..{last}" if last != config.gcs_port else str(last)
                print(
                    f"flight_sim: ground station link to {config.target_host}:{where}",
                    file=sys.stderr,
                )
            print(f"flight_sim: {describe_failsafes(config)}", file=sys.stderr)

            def ready() -> None:
                print("READY", flush=True)

            runner.run(
                duration_s=args.duration,
                stop=stop,
                on_ready=ready,
                status_interval_s=args.status_interval,
            )
        return 0
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m flight_sim")
    configure(parser)
    return main(parser.parse_args(argv))
