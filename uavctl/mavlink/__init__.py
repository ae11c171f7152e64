"""Controller side of MAVLink: links to vehicles, typed telemetry, commands, setpoint streaming.

Typical use (see docs/mavlink.md)::

    fleet = FleetLink(["udpin:0.0.0.0:14540", "udpin:0.0.0.0:14541"], tlog_path="run/traffic.tlog")
    fleet.wait_heartbeats(timeout_s=10)
    streamer = SetpointStreamer(rate_hz=20)
    take_off(fleet.vehicles, streamer, altitude_m=30)
"""

from uavctl.mavlink.commands import (
    POSITION_ONLY_MASK,
    POSITION_YAW_MASK,
    FlightMode,
    arm,
    disarm,
    hold,
    land,
    mode_name,
    send_position_target_local_ned,
    set_mode,
    set_parameter,
    takeoff,
)
from uavctl.mavlink.connection import (
    CommandError,
    CommandRefusedError,
    CommandTimeoutError,
    FleetLink,
    HeartbeatTimeoutError,
    LinkError,
    VehicleLink,
    VehicleSpec,
)
from uavctl.mavlink.frames import HomePosition, LocalNedFrame, ScenarioFrame, VehicleFrame
from uavctl.mavlink.profiles import PROFILES, AutopilotProfile, profile_for
from uavctl.mavlink.safety import AreaBox, ClampedSetpoint, clamp_setpoint
from uavctl.mavlink.signing import SigningConfig, load_signing_key
from uavctl.mavlink.streamer import PositionTarget, SetpointStreamer
from uavctl.mavlink.takeoff import is_airborne, take_off
from uavctl.mavlink.telemetry import Flavour, VehicleState
from uavctl.mavlink.tlog import TlogWriter

__all__ = [
    "POSITION_ONLY_MASK",
    "POSITION_YAW_MASK",
    "PROFILES",
    "AreaBox",
    "AutopilotProfile",
    "ClampedSetpoint",
    "CommandError",
    "CommandRefusedError",
    "CommandTimeoutError",
    "Flavour",
    "FleetLink",
    "FlightMode",
    "HeartbeatTimeoutError",
    "HomePosition",
    "LinkError",
    "LocalNedFrame",
    "PositionTarget",
    "ScenarioFrame",
    "SetpointStreamer",
    "SigningConfig",
    "TlogWriter",
    "VehicleFrame",
    "VehicleLink",
    "VehicleSpec",
    "VehicleState",
    "arm",
    "clamp_setpoint",
    "disarm",
    "hold",
    "is_airborne",
    "land",
    "load_signing_key",
    "mode_name",
    "profile_for",
    "send_position_target_local_ned",
    "set_mode",
    "set_parameter",
    "take_off",
    "takeoff",
]
