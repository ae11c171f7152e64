"""Flavours are a registry: a profile module dropped into flight_sim/flavours/ is a --flavour
choice, a ``Flavour`` member and a ``profile_for`` result, with no other file edited."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import flight_sim
from flight_sim.flavours import PROFILES, Flavour, FlavourProfile, FlavourRegistryError, profile_for
from flight_sim.flavours.ardupilot import ArduPilotProfile
from flight_sim.flavours.px4 import Px4Profile
from flight_sim.modes import Mode
from tests.flight_sim.mavclient import Client, M

NEW_FLAVOUR = '''
"""A flavour that exists only in this test: GUIDED-style setpoints, its own mode numbers."""
from typing import ClassVar

from pymavlink import mavutil

from flight_sim.flavours.base import FlavourProfile
from flight_sim.modes import Mode


class TestbedPilotProfile(FlavourProfile):
    name = "testbed"
    autopilot_type = mavutil.mavlink.MAV_AUTOPILOT_GENERIC
    custom_modes: ClassVar[dict[Mode, int]] = {
        Mode.HOLD: 11, Mode.GUIDED: 12, Mode.MISSION: 13, Mode.LAND: 14, Mode.RTL: 15,
    }
    tracking_mode = Mode.GUIDED
'''


def test_shipped_flavours_come_from_the_registry() -> None:
    assert Flavour("px4") is Flavour.PX4 and Flavour("ardupilot") is Flavour.ARDUPILOT
    assert {Flavour.PX4: Px4Profile, Flavour.ARDUPILOT: ArduPilotProfile} == PROFILES
    assert isinstance(profile_for(Flavour.PX4), Px4Profile)
    assert isinstance(profile_for("ardupilot"), ArduPilotProfile)
    with pytest.raises(ValueError, match=r"unknown flavour 'inav'; known: .*px4"):
        profile_for("inav")


def test_registry_refuses_a_taken_or_malformed_name() -> None:
    with pytest.raises(FlavourRegistryError, match=r"'px4' is already taken by .*Px4Profile"):
        type("OtherPx4", (FlavourProfile,), {"name": "px4"})
    with pytest.raises(FlavourRegistryError, match=r"'PX-4' is not a lower-case identifier"):
        type("BadName", (FlavourProfile,), {"name": "PX-4"})
    assert list(PROFILES) == list(Flavour)  # the refused classes registered nothing


def test_a_dropped_in_profile_module_is_a_new_flavour(tmp_path: Path) -> None:
    # A copy of the package with one new module in flavours/, and nothing else changed.
    package = Path(flight_sim.__file__).parent
    shutil.copytree(package, tmp_path / "flight_sim", ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "flight_sim" / "flavours" / "testbed.py").write_text(NEW_FLAVOUR)
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, *args],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )

    helptext = run("-m", "flight_sim", "--help")
    assert helptext.returncode == 0, helptext.stderr
    assert "{ardupilot,px4,testbed}" in helptext.stdout
    assert "testbed (GUIDED)" in " ".join(helptext.stdout.split())

    probe = run(
        "-c",
        textwrap.dedent("""
        import flight_sim
        from flight_sim.flavours import PROFILES, Flavour, profile_for
        from flight_sim.modes import Mode
        profile = profile_for(Flavour("testbed"))
        print(flight_sim.__file__)
        print(type(profile).__name__, Flavour.TESTBED.value, PROFILES[Flavour.TESTBED].__name__)
        print(profile.custom_mode(Mode.GUIDED), profile.mode_from_custom(13))
        print(profile_for("px4").name)
    """),
    )
    assert probe.returncode == 0, probe.stderr
    where, names, modes, px4 = probe.stdout.splitlines()
    assert Path(where).is_relative_to(tmp_path)  # the copy ran, not the installed package
    assert names == "TestbedPilotProfile testbed TestbedPilotProfile"
    assert modes == f"12 {Mode.MISSION}"
    assert px4 == "px4"

    # The simulator speaks it: vehicles started with the new flavour report its autopilot id and
    # its own custom_mode numbers in HEARTBEAT over real UDP.
    client = Client()
    try:
        ports = ["--bind-port", "0", "--base-port", str(client.port), "--status-interval", "0"]
        sim = run("-m", "flight_sim", "--flavour", "testbed", *ports, "--duration", "3")
        assert sim.returncode == 0, sim.stderr
        assert sim.stdout.splitlines() == ["READY"]
        beats = [m for m in client.drain() if m.get_type() == "HEARTBEAT"]
    finally:
        client.close()
    assert beats, "no HEARTBEAT from the simulator"
    assert {m.autopilot for m in beats} == {M.MAV_AUTOPILOT_GENERIC}
    assert {m.custom_mode for m in beats} <= {11, 12, 13, 14, 15}
