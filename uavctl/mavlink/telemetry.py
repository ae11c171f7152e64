"""Typed telemetry: the latest state of one vehicle, with units in every field name."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from uavctl.mavlink.frames import HomePosition
from uavctl.mavlink.profiles import Flavour

__all__ = ["Flavour", "HomePosition", "VehicleState"]

NAN = math.nan


@dataclass(frozen=True)
class VehicleState:
    """Snapshot of one vehicle's telemetry; a field is NaN / None until its message arrived.

    Positions are in the vehicle's local NED frame (LOCAL_POSITION_NED, about its local origin,
    see `HomePosition`); `time_boot_ms` is the vehicle's clock (sim time for a simulator).
    `*_monotonic_s` are this process's `time.monotonic()` when the message arrived.
    """

    system_id: int
    time_boot_ms: int | None = None
    north_m: float = NAN
    east_m: float = NAN
    down_m: float = NAN
    vn_m_s: float = NAN
    ve_m_s: float = NAN
    vd_m_s: float = NAN
    lat_deg: float = NAN
    lon_deg: float = NAN
    alt_msl_m: float = NAN
    relative_alt_m: float = NAN
    heading_deg: float = NAN
    roll_deg: float = NAN
    pitch_deg: float = NAN
    yaw_deg: float = NAN
    armed: bool = False
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    mav_type: int = 0
    autopilot: int = 0
    flavour: Flavour | None = None
    landed_state: int = 0  # MAV_LANDED_STATE; 0 = UNDEFINED (no EXTENDED_SYS_STATE yet)
    home: HomePosition | None = None
    last_heartbeat_monotonic_s: float | None = None
    local_position_monotonic_s: float | None = None
    heartbeat_count: int = 0
    reboot_count: int = 0  # times time_boot_ms went backwards (vehicle restarted)

    @property
    def has_local_position(self) -> bool:
        return self.local_position_monotonic_s is not None

    @property
    def height_m(self) -> float:
        """Height above the local origin (-down_m)."""
        return -self.down_m


REBOOT_BACKSTEP_MS = 1000  # time_boot_ms going back by more than this means the vehicle restarted
UINT16_UNKNOWN = 65535  # GLOBAL_POSITION_INT.hdg when unknown
MAV_MODE_FLAG_SAFETY_ARMED = 128


def with_boot_time(s: VehicleState, time_boot_ms: int) -> VehicleState:
    """The vehicle clock rule: a step back of more than a second is a restart (home forgotten)."""
    if s.time_boot_ms is not None and time_boot_ms + REBOOT_BACKSTEP_MS < s.time_boot_ms:
        return replace(s, time_boot_ms=time_boot_ms, reboot_count=s.reboot_count + 1, home=None)
    return replace(s, time_boot_ms=time_boot_ms)


def apply_message(s: VehicleState, msg: Any, now_s: float) -> VehicleState:
    """The one telemetry decoder: `s` updated by one message from the vehicle (received at
    `now_s`). Used live by `VehicleLink` and offline by the tlog reader of `uavctl replay`, so
    both see the same positions, homes and restarts. HEARTBEATs of non-vehicles are the
    caller's to filter; COMMAND_ACK and other messages leave the state as it is."""
    from uavctl.mavlink.profiles import profile_of_autopilot

    mtype = msg.get_type()
    if mtype == "HEARTBEAT":
        profile = profile_of_autopilot(msg.autopilot)
        return replace(
            s,
            armed=bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
            base_mode=msg.base_mode,
            custom_mode=msg.custom_mode,
            system_status=msg.system_status,
            mav_type=msg.type,
            autopilot=msg.autopilot,
            flavour=None if profile is None else profile.flavour,
            last_heartbeat_monotonic_s=now_s,
            heartbeat_count=s.heartbeat_count + 1,
        )
    if mtype == "LOCAL_POSITION_NED":
        s = with_boot_time(s, msg.time_boot_ms)
        return replace(
            s,
            north_m=msg.x,
            east_m=msg.y,
            down_m=msg.z,
            vn_m_s=msg.vx,
            ve_m_s=msg.vy,
            vd_m_s=msg.vz,
            local_position_monotonic_s=now_s,
        )
    if mtype == "GLOBAL_POSITION_INT":
        s = with_boot_time(s, msg.time_boot_ms)
        return replace(
            s,
            lat_deg=msg.lat * 1e-7,
            lon_deg=msg.lon * 1e-7,
            alt_msl_m=msg.alt * 1e-3,
            relative_alt_m=msg.relative_alt * 1e-3,
            heading_deg=math.nan if msg.hdg == UINT16_UNKNOWN else msg.hdg * 1e-2,
        )
    if mtype == "ATTITUDE":
        return replace(
            s,
            roll_deg=math.degrees(msg.roll),
            pitch_deg=math.degrees(msg.pitch),
            yaw_deg=math.degrees(msg.yaw),
        )
    if mtype == "EXTENDED_SYS_STATE":
        return replace(s, landed_state=msg.landed_state)
    if mtype == "HOME_POSITION":
        return replace(
            s,
            home=HomePosition(
                lat_deg=msg.latitude * 1e-7,
                lon_deg=msg.longitude * 1e-7,
                alt_msl_m=msg.altitude * 1e-3,
                x_m=msg.x,
                y_m=msg.y,
                z_m=msg.z,
            ),
        )
    return s
