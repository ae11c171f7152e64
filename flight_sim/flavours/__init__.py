"""Autopilot flavours: one profile per flavour. Adding one is a new module here and two lines
below (its ``Flavour`` member and its ``PROFILES`` entry)."""

from __future__ import annotations

import enum

from flight_sim.flavours.ardupilot import ArduPilotProfile
from flight_sim.flavours.base import FlavourProfile
from flight_sim.flavours.px4 import Px4Profile


class Flavour(enum.Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


PROFILES: dict[Flavour, type[FlavourProfile]] = {
    Flavour.PX4: Px4Profile,
    Flavour.ARDUPILOT: ArduPilotProfile,
}


def profile_for(flavour: Flavour) -> FlavourProfile:
    return PROFILES[flavour]()


__all__ = ["PROFILES", "Flavour", "FlavourProfile", "profile_for"]
