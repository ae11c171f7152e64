"""What an autopilot flavour decides: the one place flight_sim asks "what would PX4 / ArduPilot
do here?". A flavour is a ``FlavourProfile`` subclass with a ``name``, in a module of this
package: defining the class registers it (``__init_subclass__``) and ``flight_sim.flavours``
imports every module here; nothing else in flight_sim branches on the flavour."""

from __future__ import annotations

import math
import re
import struct
from typing import ClassVar

from pymavlink import mavutil

from flight_sim.modes import Mode

M = mavutil.mavlink

# name -> profile class, in registration order; filled by FlavourProfile.__init_subclass__.
REGISTRY: dict[str, type[FlavourProfile]] = {}
# lower-case identifier: the name is a --flavour choice and, upper-cased, a Flavour member
_NAME_RE = re.compile(r"[a-z][a-z0-9_]*")


class FlavourRegistryError(ValueError):
    """A profile with a bad name, or a name that another profile already has."""


class FlavourProfile:
    """Defaults shared by the flavours; a profile overrides what its autopilot does differently."""

    name: str = ""
    autopilot_type: int = M.MAV_AUTOPILOT_GENERIC
    # The logical mode -> HEARTBEAT.custom_mode of this flavour (its keys are the allowed modes).
    custom_modes: ClassVar[dict[Mode, int]] = {}
    tracking_mode: Mode = Mode.GUIDED  # where position/velocity setpoints are flown
    reposition_mode: Mode = Mode.HOLD  # the mode DO_REPOSITION leaves the vehicle in
    mission_mode: Mode = Mode.MISSION
    takeoff_mode: Mode | None = None  # the mode NAV_TAKEOFF switches to (None: stay)
    after_takeoff_mode: Mode | None = None  # the mode a finished TAKEOFF-mode climb ends in
    after_landing_mode: Mode | None = None  # the mode after touchdown and disarm (None: stay)
    int_params_bytewise: bool = False  # integer parameters sent bytewise in the float field
    supports_orbit: bool = False
    # Mission uploads: refuse items this simulator cannot fly (PX4) or accept and skip them in
    # flight (ArduPilot); ArduPilot's mission item 0 is home, the mission proper starts at 1.
    rejects_unknown_items: bool = True
    mission_seq0_is_home: bool = False
    # COMMAND_ACK result for SET_MESSAGE_INTERVAL on an essential stream (HEARTBEAT).
    essential_interval_result: int = M.MAV_RESULT_DENIED
    # POSITION_TARGET_LOCAL_NED carries the yaw / yaw-rate target (PX4's position setpoint does;
    # ArduPilot's GUIDED target report sets YAW_IGNORE | YAW_RATE_IGNORE).
    position_target_reports_yaw: bool = True
    # Geofence: the parameter that sets the breach action and its values -> logical actions
    # ("none", "hold", "rtl", "land").
    fence_action_param: str = "GF_ACTION"
    fence_actions: ClassVar[dict[int, str]] = {0: "none", 1: "none", 2: "hold", 3: "rtl", 5: "land"}
    default_fence_action: int = 2
    # Altitude limits of the uploaded fence, metres above home (0 = off): the parameter names.
    fence_alt_max_param: str = "GF_MAX_VER_DIST"
    fence_alt_min_param: str | None = None

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        name = cls.__dict__.get("name")
        if name is None:  # an intermediate base sharing defaults: not a flavour itself
            return
        where = f"{cls.__module__}.{cls.__qualname__}"
        if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
            raise FlavourRegistryError(
                f"{where}: flavour name {name!r} is not a lower-case identifier"
            )
        other = REGISTRY.get(name)
        # the same class defined again (a module reloaded) replaces itself; another one is a clash
        if other is not None and (other.__module__, other.__qualname__) != (
            cls.__module__,
            cls.__qualname__,
        ):
            raise FlavourRegistryError(
                f"{where}: flavour name {name!r} is already taken by "
                f"{other.__module__}.{other.__qualname__}"
            )
        REGISTRY[name] = cls

    def __init__(self) -> None:
        self._modes_by_custom = {value: mode for mode, value in self.custom_modes.items()}

    @property
    def modes(self) -> frozenset[Mode]:
        return frozenset(self.custom_modes)

    def custom_mode(self, mode: Mode) -> int:
        """HEARTBEAT.custom_mode that reports ``mode``."""
        return self.custom_modes[mode]

    def mode_from_custom(self, custom: int) -> Mode | None:
        """The mode of a whole custom_mode (SET_MODE, HEARTBEAT), or None if there is none."""
        return self._modes_by_custom.get(custom)

    def mode_from_do_set_mode(self, param2: float, param3: float) -> Mode | None:
        """The mode MAV_CMD_DO_SET_MODE asks for with params 2 and 3."""
        return self.mode_from_custom(int(param2))

    def takeoff_height_m(
        self, alt_param: float, home_alt_m: float, default_m: float, mode: Mode
    ) -> float | None:
        """Height above home NAV_TAKEOFF's param 7 asks for (NaN: ``default_m``); None = deny."""
        return alt_param if math.isfinite(alt_param) else default_m

    def encode_int_param(self, value: int) -> float:
        if self.int_params_bytewise:
            return struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return float(value)

    def decode_int_param(self, value: float, param_type: int) -> float:
        if self.int_params_bytewise and param_type == M.MAV_PARAM_TYPE_INT32:
            return float(struct.unpack("<i", struct.pack("<f", value))[0])
        return value

    def fence_action(self, value: int) -> str:
        return self.fence_actions.get(int(value), "hold")
