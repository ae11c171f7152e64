"""Vehicle commands (arm, modes, take-off, land, hold) and position setpoints.

Every command is a COMMAND_LONG that waits for its COMMAND_ACK (`VehicleLink.command_long`:
timeout, retries, `CommandRefusedError` naming the MAV_RESULT). Modes come from the flavour's
profile (`uavctl.mavlink.profiles`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavctl.mavlink.connection import LinkError, VehicleLink
from uavctl.mavlink.profiles import Flavour, FlightMode, ModeSetting, profile_for

# COMPONENT_ARM_DISARM param1 values
ARM = 1.0
DISARM = 0.0

# --- SET_POSITION_TARGET_LOCAL_NED type masks (a set bit means "ignore this field") ------------
_IGNORE_VELOCITY = (
    mavlink2.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_VZ_IGNORE
)
_IGNORE_ACCELERATION = (
    mavlink2.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)
POSITION_YAW_MASK = (
    _IGNORE_VELOCITY | _IGNORE_ACCELERATION | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
"""Position + yaw; velocity, acceleration and yaw rate ignored."""
POSITION_ONLY_MASK = POSITION_YAW_MASK | mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE
"""Position only; the vehicle keeps its own heading."""
POSITION_VELOCITY_MASK = (
    _IGNORE_ACCELERATION
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
"""Position + velocity feed-forward (a trajectory sample); the vehicle keeps its own heading.
ArduPilot GUIDED and PX4 OFFBOARD both fly position with velocity feed-forward."""


def mode_name(flavour: Flavour | None, custom_mode: int) -> str:
    """Human-readable name of a HEARTBEAT custom_mode ("OFFBOARD", "GUIDED", ... or the number)."""
    if flavour is None:
        return f"custom_mode={custom_mode}"
    return profile_for(flavour).mode_name(custom_mode)


def vehicle_flavour(link: VehicleLink, flavour: Flavour | None = None) -> Flavour:
    """The given flavour, else the one the vehicle's HEARTBEAT autopilot field implies."""
    if flavour is not None:
        return flavour
    reported = link.state().flavour
    if reported is None:
        raise LinkError(
            f"vehicle {link.name}: flavour unknown (no PX4/ArduPilot HEARTBEAT yet); pass flavour="
        )
    return reported


def mode_setting(flavour: Flavour, mode: FlightMode) -> ModeSetting:
    return profile_for(flavour).mode(mode)


def in_mode(link: VehicleLink, mode: FlightMode, flavour: Flavour | None = None) -> bool:
    """True if the vehicle's last HEARTBEAT reports `mode`."""
    setting = mode_setting(vehicle_flavour(link, flavour), mode)
    return link.state().custom_mode == setting.custom_mode


def arm(link: VehicleLink, *, timeout_s: float = 1.0, attempts: int = 3) -> None:
    link.command_long(
        mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (ARM,), timeout_s=timeout_s, attempts=attempts
    )


def disarm(link: VehicleLink, *, timeout_s: float = 1.0, attempts: int = 3) -> None:
    link.command_long(
        mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (DISARM,), timeout_s=timeout_s, attempts=attempts
    )


def set_mode(
    link: VehicleLink,
    mode: FlightMode,
    *,
    flavour: Flavour | None = None,
    timeout_s: float = 1.0,
    attempts: int = 3,
    confirm_timeout_s: float | None = None,
) -> None:
    """MAV_CMD_DO_SET_MODE with the flavour's custom mode; waits for the ACK.

    With `confirm_timeout_s`, also waits until a HEARTBEAT reports the new mode.
    """
    setting = mode_setting(vehicle_flavour(link, flavour), mode)
    link.command_long(
        mavlink2.MAV_CMD_DO_SET_MODE,
        (float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), setting.param2, setting.param3),
        timeout_s=timeout_s,
        attempts=attempts,
    )
    if confirm_timeout_s is not None:
        link.wait_for(
            lambda s: s.custom_mode == setting.custom_mode,
            confirm_timeout_s,
            f"HEARTBEAT in mode {setting.name}",
        )


def takeoff(
    link: VehicleLink, altitude_m: float, *, timeout_s: float = 1.0, attempts: int = 3
) -> None:
    """MAV_CMD_NAV_TAKEOFF to `altitude_m` above home (param7; ArduPilot: relative altitude)."""
    nan = math.nan  # NaN = "use current" for yaw/lat/lon per the MAVLink spec
    link.command_long(
        mavlink2.MAV_CMD_NAV_TAKEOFF,
        (0.0, 0.0, 0.0, nan, nan, nan, altitude_m),
        timeout_s=timeout_s,
        attempts=attempts,
    )


def land(link: VehicleLink, *, timeout_s: float = 1.0, attempts: int = 3) -> None:
    """MAV_CMD_NAV_LAND at the current position."""
    nan = math.nan
    link.command_long(
        mavlink2.MAV_CMD_NAV_LAND,
        (0.0, 0.0, 0.0, nan, nan, nan, nan),
        timeout_s=timeout_s,
        attempts=attempts,
    )


def hold(
    link: VehicleLink, *, flavour: Flavour | None = None, timeout_s: float = 1.0, attempts: int = 3
) -> None:
    """Switch to the flavour's hold mode (PX4 HOLD, ArduPilot LOITER)."""
    set_mode(link, FlightMode.HOLD, flavour=flavour, timeout_s=timeout_s, attempts=attempts)


def send_position_target_local_ned(
    link: VehicleLink,
    north_m: float,
    east_m: float,
    down_m: float,
    yaw_deg: float | None = None,
    velocity_ned_m_s: tuple[float, float, float] | None = None,
) -> None:
    """One SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) to the vehicle.

    `yaw_deg` (0 = north, clockwise) selects POSITION_YAW_MASK; None selects POSITION_ONLY_MASK.
    `velocity_ned_m_s` (north, east, down) adds the velocity as feed-forward
    (POSITION_VELOCITY_MASK; the heading is then the vehicle's own, `yaw_deg` must be None).
    """
    system_id = link.system_id
    if system_id is None:
        raise LinkError(f"vehicle at {link.url}: system id unknown (wait_heartbeat() first)")
    vn = ve = vd = 0.0
    if velocity_ned_m_s is not None:
        if yaw_deg is not None:
            raise ValueError("a velocity feed-forward keeps the vehicle's heading: no yaw_deg")
        mask = POSITION_VELOCITY_MASK
        vn, ve, vd = velocity_ned_m_s
    else:
        mask = POSITION_ONLY_MASK if yaw_deg is None else POSITION_YAW_MASK
    yaw_rad = 0.0 if yaw_deg is None else math.radians(yaw_deg)
    msg = link.mav.set_position_target_local_ned_encode(
        link.boot_time_ms(),
        system_id,
        mavlink2.MAV_COMP_ID_AUTOPILOT1,
        mavlink2.MAV_FRAME_LOCAL_NED,
        mask,
        north_m,
        east_m,
        down_m,
        vn,
        ve,
        vd,
        0.0,
        0.0,
        0.0,
        yaw_rad,
        0.0,
    )
    link.send(msg)


def _await_param_value(
    link: VehicleLink, name: str, send: Callable[[], None], *, timeout_s: float, attempts: int
) -> float:
    """send() until a PARAM_VALUE for `name` comes back; its value."""
    for _ in range(attempts):
        seen = link.message_count("PARAM_VALUE")
        send()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if link.message_count("PARAM_VALUE") > seen:
                reply = link.latest_message("PARAM_VALUE")
                reply_id = reply.param_id
                if isinstance(reply_id, bytes):
                    reply_id = reply_id.decode("ascii", "replace")
                if reply_id.rstrip("\x00") == name:
                    return float(reply.param_value)
                seen = link.message_count("PARAM_VALUE")
            time.sleep(0.01)
    raise LinkError(f"vehicle {link.name}: no PARAM_VALUE for {name} after {attempts} tries")


def _system_id(link: VehicleLink) -> int:
    if link.system_id is None:
        raise LinkError(f"vehicle at {link.url}: system id unknown (wait_heartbeat() first)")
    return link.system_id


def set_parameter(
    link: VehicleLink, name: str, value: float, *, timeout_s: float = 1.0, attempts: int = 3
) -> float:
    """PARAM_SET a REAL32 parameter and wait for the vehicle's PARAM_VALUE; returns its value.

    The vehicle answers a PARAM_SET with the value it now holds (unchanged if it refused), so the
    caller compares. Raises `LinkError` if it never answers.
    """
    system_id = _system_id(link)
    msg = link.mav.param_set_encode(
        system_id,
        mavlink2.MAV_COMP_ID_AUTOPILOT1,
        name.encode("ascii"),
        float(value),
        mavlink2.MAV_PARAM_TYPE_REAL32,
    )
    return _await_param_value(
        link, name, lambda: link.send(msg), timeout_s=timeout_s, attempts=attempts
    )


def get_parameter(
    link: VehicleLink, name: str, *, timeout_s: float = 1.0, attempts: int = 3
) -> float:
    """PARAM_REQUEST_READ one parameter by name; returns the vehicle's value. Raises `LinkError`
    if it never answers (e.g. a parameter this autopilot does not have)."""
    system_id = _system_id(link)
    msg = link.mav.param_request_read_encode(
        system_id, mavlink2.MAV_COMP_ID_AUTOPILOT1, name.encode("ascii"), -1
    )
    return _await_param_value(
        link, name, lambda: link.send(msg), timeout_s=timeout_s, attempts=attempts
    )
