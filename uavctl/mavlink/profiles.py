"""One profile per autopilot flavour: everything the controller side knows about PX4 / ArduPilot.

A profile holds the flavour's HEARTBEAT autopilot id, its mode table (how DO_SET_MODE asks for a
mode and how HEARTBEAT.custom_mode reports it), its take-off sequence, its horizontal speed
parameter, its geofence altitude parameters and how many setpoints it wants before it accepts
the position mode. Telemetry, connection, commands, take-off, the geofence (mission), the
controller and `uavctl run` read it from here, so a new flavour is one more `AutopilotProfile`
in `PROFILES` (and its `Flavour` member).

- PX4: HEARTBEAT.custom_mode = main << 16 | sub << 24; MAV_CMD_DO_SET_MODE takes
  param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main mode, param3 = sub mode.
- ArduPilot Copter: custom_mode = mode number; DO_SET_MODE param2 = mode number.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


class Flavour(StrEnum):
    """Autopilot convention a vehicle speaks (custom modes, take-off sequence)."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class FlightMode(StrEnum):
    """Flavour-independent modes the controller uses."""

    POSITION = "position"  # follow position setpoints: PX4 OFFBOARD, ArduPilot GUIDED
    HOLD = "hold"  # PX4 AUTO.LOITER (HOLD), ArduPilot LOITER
    LAND = "land"
    RTL = "rtl"
    TAKEOFF = "takeoff"  # PX4 only (ArduPilot takes off in GUIDED with NAV_TAKEOFF)
    BRAKE = "brake"  # ArduPilot only


class TakeoffSequence(StrEnum):
    # stream setpoints at the current position (the mode is refused without them), arm, switch to
    # the position mode, then raise the setpoint to the take-off altitude (PX4 OFFBOARD)
    PRESTREAM_THEN_POSITION_MODE = "prestream-then-position-mode"
    # position mode, arm, MAV_CMD_NAV_TAKEOFF; targets only once at altitude (ArduPilot GUIDED,
    # which ignores position targets while landed)
    POSITION_MODE_THEN_NAV_TAKEOFF = "position-mode-then-nav-takeoff"


@dataclass(frozen=True)
class ModeSetting:
    """How to request a mode (DO_SET_MODE params) and how the heartbeat reports it."""

    name: str
    custom_mode: int  # HEARTBEAT.custom_mode when active
    param2: float
    param3: float = 0.0


@dataclass(frozen=True)
class SpeedParam:
    """A horizontal limit parameter (speed, or acceleration) and its unit: the SI value (m/s,
    m/s²) is the parameter's value × `m_s_per_unit`."""

    name: str
    m_s_per_unit: float

    def to_units(self, m_s: float) -> float:
        return m_s / self.m_s_per_unit

    def to_m_s(self, value: float) -> float:
        return value * self.m_s_per_unit


@dataclass(frozen=True)
class AutopilotProfile:
    flavour: Flavour
    autopilot: int  # HEARTBEAT.autopilot (MAV_AUTOPILOT_*)
    modes: Mapping[FlightMode, ModeSetting]
    takeoff: TakeoffSequence
    speed_limit: SpeedParam
    # the horizontal acceleration limit of its position controller (m/s² per unit); the
    # controller's trajectories read it and never ask for more
    accel_limit: SpeedParam
    # geofence altitude parameters (max, min or None), metres above home
    fence_alt_params: tuple[str, str | None]
    prestream_setpoints: int = 0  # sent before asking for the position mode

    def mode(self, mode: FlightMode) -> ModeSetting:
        try:
            return self.modes[mode]
        except KeyError:
            flavour = self.flavour.value
            raise ValueError(f"mode {mode.value!r} does not exist for {flavour}") from None

    def is_mode(self, mode: FlightMode, custom_mode: int) -> bool:
        setting = self.modes.get(mode)
        return setting is not None and setting.custom_mode == custom_mode

    def mode_name(self, custom_mode: int) -> str:
        for setting in self.modes.values():
            if setting.custom_mode == custom_mode:
                return setting.name
        return f"custom_mode={custom_mode}"


# --- PX4 custom modes (px4_custom_mode.h) ------------------------------------------------------
PX4_MAIN_MODE_POSCTL = 3
PX4_MAIN_MODE_AUTO = 4
PX4_MAIN_MODE_OFFBOARD = 6
PX4_SUB_MODE_AUTO_TAKEOFF = 2
PX4_SUB_MODE_AUTO_LOITER = 3
PX4_SUB_MODE_AUTO_RTL = 5
PX4_SUB_MODE_AUTO_LAND = 6
PX4_MAIN_MODE_SHIFT = 16
PX4_SUB_MODE_SHIFT = 24

# --- ArduPilot Copter modes (mode.h) ------------------------------------------------------------
ARDUCOPTER_MODE_GUIDED = 4
ARDUCOPTER_MODE_LOITER = 5
ARDUCOPTER_MODE_RTL = 6
ARDUCOPTER_MODE_LAND = 9
ARDUCOPTER_MODE_BRAKE = 17


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4's HEARTBEAT.custom_mode for a main/sub mode pair."""
    return (main_mode << PX4_MAIN_MODE_SHIFT) | (sub_mode << PX4_SUB_MODE_SHIFT)


def _px4(name: str, main: int, sub: int = 0) -> ModeSetting:
    return ModeSetting(name, px4_custom_mode(main, sub), float(main), float(sub))


def _apm(name: str, number: int) -> ModeSetting:
    return ModeSetting(name, number, float(number))


PX4 = AutopilotProfile(
    flavour=Flavour.PX4,
    autopilot=mavlink2.MAV_AUTOPILOT_PX4,
    modes={
        FlightMode.POSITION: _px4("OFFBOARD", PX4_MAIN_MODE_OFFBOARD),
        FlightMode.HOLD: _px4("HOLD", PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER),
        FlightMode.LAND: _px4("LAND", PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LAND),
        FlightMode.RTL: _px4("RTL", PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_RTL),
        FlightMode.TAKEOFF: _px4("TAKEOFF", PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_TAKEOFF),
    },
    takeoff=TakeoffSequence.PRESTREAM_THEN_POSITION_MODE,
    speed_limit=SpeedParam("MPC_XY_VEL_MAX", 1.0),
    accel_limit=SpeedParam("MPC_ACC_HOR_MAX", 1.0),
    fence_alt_params=("GF_MAX_VER_DIST", None),
    prestream_setpoints=10,  # PX4 wants > 2 Hz before OFFBOARD: 0.5 s at 20 Hz
)

ARDUPILOT = AutopilotProfile(
    flavour=Flavour.ARDUPILOT,
    autopilot=mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes={
        FlightMode.POSITION: _apm("GUIDED", ARDUCOPTER_MODE_GUIDED),
        FlightMode.HOLD: _apm("LOITER", ARDUCOPTER_MODE_LOITER),
        FlightMode.LAND: _apm("LAND", ARDUCOPTER_MODE_LAND),
        FlightMode.RTL: _apm("RTL", ARDUCOPTER_MODE_RTL),
        FlightMode.BRAKE: _apm("BRAKE", ARDUCOPTER_MODE_BRAKE),
    },
    takeoff=TakeoffSequence.POSITION_MODE_THEN_NAV_TAKEOFF,
    speed_limit=SpeedParam("WPNAV_SPEED", 0.01),  # cm/s
    accel_limit=SpeedParam("WPNAV_ACCEL", 0.01),  # cm/s²
    fence_alt_params=("FENCE_ALT_MAX", "FENCE_ALT_MIN"),
)

PROFILES: dict[Flavour, AutopilotProfile] = {p.flavour: p for p in (PX4, ARDUPILOT)}


def profile_for(flavour: Flavour | str) -> AutopilotProfile:
    try:
        return PROFILES[Flavour(flavour)]
    except (KeyError, ValueError):
        known = ", ".join(str(f) for f in PROFILES)
        raise ValueError(f"unknown autopilot flavour {flavour!r}; known: {known}") from None


def profile_of_autopilot(autopilot: int) -> AutopilotProfile | None:
    """The profile whose HEARTBEAT.autopilot id this is, else None."""
    return next((p for p in PROFILES.values() if p.autopilot == autopilot), None)
