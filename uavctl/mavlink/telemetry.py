"""Typed telemetry: the latest state of one vehicle, with units in every field name."""

from __future__ import annotations

import math
from dataclasses import dataclass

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
