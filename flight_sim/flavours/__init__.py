"""Autopilot flavours, a registry: one profile module per flavour.

Adding a flavour is one new module here, ``flight_sim/flavours/NAME.py``, defining a
``FlavourProfile`` subclass (``base.py``) with ``name = "NAME"``. Defining the class registers it;
importing this package imports every module in it (``pkgutil``), and ``Flavour``, ``PROFILES``,
``profile_for`` and the CLI's ``--flavour`` choices are built from that registry. The controller
side keeps its own profile (``uavctl/mavlink/profiles.py``): the two meet only over MAVLink.

``Flavour`` is an enum built at import time with one member per registered profile, named by its
upper-cased name (``Flavour.PX4``, ``Flavour("px4")``)."""

from __future__ import annotations

import enum
import importlib
import pkgutil
from typing import TYPE_CHECKING

from flight_sim.flavours.base import REGISTRY, FlavourProfile, FlavourRegistryError

# modules of this package that define no flavour, skipped by discovery
_NOT_FLAVOUR_MODULES = frozenset({"base"})


def _discover() -> None:
    for info in pkgutil.iter_modules(__path__):
        if info.name not in _NOT_FLAVOUR_MODULES and not info.name.startswith("_"):
            importlib.import_module(f"{__name__}.{info.name}")


_discover()

if TYPE_CHECKING:
    # The type checker cannot see an enum built at run time: it sees the shipped flavours, which
    # flight_sim's code and tests name. The runtime enum below holds every registered flavour.
    class Flavour(enum.Enum):
        PX4 = "px4"
        ARDUPILOT = "ardupilot"

else:
    Flavour = enum.Enum(
        "Flavour",
        [(name.upper(), name) for name in REGISTRY],
        module=__name__,
        qualname="Flavour",
    )

PROFILES: dict[Flavour, type[FlavourProfile]] = {
    Flavour(name): profile for name, profile in REGISTRY.items()
}


def profile_for(flavour: Flavour | str) -> FlavourProfile:
    """A fresh profile of ``flavour`` (a member or its name); ValueError naming the known ones."""
    try:
        member = Flavour(flavour)
    except ValueError:
        known = ", ".join(f.value for f in Flavour)
        raise ValueError(f"unknown flavour {flavour!r}; known: {known}") from None
    return PROFILES[member]()


__all__ = ["PROFILES", "Flavour", "FlavourProfile", "FlavourRegistryError", "profile_for"]
