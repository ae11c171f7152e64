"""Flight modes: the logical modes flight_sim flies, and how PX4 and ArduPilot Copter number them.

PX4 packs its mode into HEARTBEAT.custom_mode as ``main << 16 | sub << 24``; ArduPilot Copter uses
a plain mode number.
"""

from __future__ import annotations

import enum


class Flavour(enum.Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class Mode(enum.Enum):
    """What the vehicle does; each flavour reports it with its own custom_mode."""

    HOLD = "hold"  # PX4 AUTO.LOITER ("Hold"), ArduPilot LOITER
    POSCTL = "posctl"  # PX4 POSCTL: flown as hold (no sticks here)
    BRAKE = "brake"  # ArduPilot BRAKE: flown as hold
    TAKEOFF = "takeoff"  # PX4 AUTO.TAKEOFF
    OFFBOARD = "offboard"  # PX4 OFFBOARD
    GUIDED = "guided"  # ArduPilot GUIDED
    LAND = "land"
    RTL = "rtl"


# PX4 main modes and AUTO sub modes (px4_custom_mode.h).
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_SUB_AUTO_TAKEOFF = 2
PX4_SUB_AUTO_LOITER = 3
PX4_SUB_AUTO_RTL = 5
PX4_SUB_AUTO_LAND = 6

# ArduPilot Copter mode numbers.
APM_GUIDED = 4
APM_LOITER = 5
APM_RTL = 6
APM_LAND = 9
APM_BRAKE = 17


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT.custom_mode for a main/sub mode pair."""
    return (main << 16) | (sub << 24)


PX4_MODES: dict[tuple[int, int], Mode] = {
    (PX4_MAIN_POSCTL, 0): Mode.POSCTL,
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER): Mode.HOLD,
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_TAKEOFF): Mode.TAKEOFF,
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND): Mode.LAND,
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_RTL): Mode.RTL,
    (PX4_MAIN_OFFBOARD, 0): Mode.OFFBOARD,
}
APM_MODES: dict[int, Mode] = {
    APM_GUIDED: Mode.GUIDED,
    APM_LOITER: Mode.HOLD,
    APM_RTL: Mode.RTL,
    APM_LAND: Mode.LAND,
    APM_BRAKE: Mode.BRAKE,
}
_PX4_CUSTOM = {mode: px4_custom_mode(*key) for key, mode in PX4_MODES.items()}
_APM_CUSTOM = {mode: number for number, mode in APM_MODES.items()}
HOLD_LIKE = frozenset({Mode.HOLD, Mode.POSCTL, Mode.BRAKE})
TRACKING = frozenset({Mode.OFFBOARD, Mode.GUIDED})


def custom_mode(flavour: Flavour, mode: Mode) -> int:
    """HEARTBEAT.custom_mode that reports ``mode`` in ``flavour``'s numbering."""
    table = _PX4_CUSTOM if flavour is Flavour.PX4 else _APM_CUSTOM
    return table[mode]


def decode_mode(flavour: Flavour, custom: int, sub: int | None = None) -> Mode | None:
    """The mode a DO_SET_MODE / SET_MODE asks for, or None if this flavour has no such mode.

    PX4: ``custom`` is the main mode and ``sub`` the sub mode (DO_SET_MODE params 2 and 3), or,
    with ``sub=None``, a whole packed custom_mode (SET_MODE)."""
    if flavour is Flavour.PX4:
        if sub is None:
            main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
        else:
            main = custom
        if main != PX4_MAIN_AUTO:
            sub = 0
        return PX4_MODES.get((main, sub))
    return APM_MODES.get(custom)


def hold_mode(flavour: Flavour) -> Mode:
    return Mode.HOLD


def tracking_mode(flavour: Flavour) -> Mode:
    """The mode in which setpoints are flown: OFFBOARD (PX4) or GUIDED (ArduPilot)."""
    return Mode.OFFBOARD if flavour is Flavour.PX4 else Mode.GUIDED


def mode_allowed(flavour: Flavour, mode: Mode) -> bool:
    if flavour is Flavour.PX4:
        return mode in _PX4_CUSTOM
    return mode in _APM_CUSTOM
