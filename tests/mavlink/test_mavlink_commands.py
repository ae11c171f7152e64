"""Commands, modes and take-off sequences per flavour, against fake vehicles over loopback UDP."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavctl.mavlink import (
    POSITION_ONLY_MASK,
    POSITION_YAW_MASK,
    CommandRefusedError,
    CommandTimeoutError,
    FlightMode,
    PositionTarget,
    SetpointStreamer,
    VehicleLink,
    arm,
    hold,
    land,
    mode_name,
    send_position_target_local_ned,
    set_mode,
    take_off,
)
from uavctl.mavlink.profiles import PROFILES, px4_custom_mode
from uavctl.mavlink.telemetry import Flavour


def _open(port: int) -> VehicleLink:
    link = VehicleLink.open(f"udpin:127.0.0.1:{port}")
    link.wait_heartbeat(5)
    return link


def test_mode_table_values() -> None:
    assert PROFILES[Flavour.PX4].modes[FlightMode.POSITION].custom_mode == 6 << 16
    assert PROFILES[Flavour.PX4].modes[FlightMode.HOLD].custom_mode == px4_custom_mode(4, 3)
    assert PROFILES[Flavour.PX4].modes[FlightMode.LAND].custom_mode == (4 << 16) | (6 << 24)
    assert PROFILES[Flavour.ARDUPILOT].modes[FlightMode.POSITION].custom_mode == 4
    assert PROFILES[Flavour.ARDUPILOT].modes[FlightMode.BRAKE].custom_mode == 17
    assert mode_name(Flavour.ARDUPILOT, 9) == "LAND"
    assert POSITION_ONLY_MASK == 0b1101_1111_1000  # pymavlink names; the bare value as a check
    assert POSITION_YAW_MASK == POSITION_ONLY_MASK & ~mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE


def test_every_flavour_profile_is_complete_and_used_by_the_cli() -> None:
    """Issue 11.4: a flavour is one profile; what the controller needs is in every profile."""
    import subprocess
    import sys

    from uavctl.mavlink.connection import flavour_of_autopilot
    from uavctl.mavlink.profiles import profile_for, profile_of_autopilot

    for flavour, profile in PROFILES.items():
        assert profile.flavour is flavour and profile_for(str(flavour)) is profile
        assert profile_of_autopilot(profile.autopilot) is profile
        assert flavour_of_autopilot(profile.autopilot) is flavour
        for mode in (FlightMode.POSITION, FlightMode.HOLD, FlightMode.LAND, FlightMode.RTL):
            setting = profile.mode(mode)
            assert profile.is_mode(mode, setting.custom_mode)
            assert profile.mode_name(setting.custom_mode) == setting.name
        assert profile.speed_limit.to_m_s(profile.speed_limit.to_units(7.5)) == pytest.approx(7.5)
        assert profile.fence_alt_params[0]  # the geofence needs at least a ceiling parameter
    assert PROFILES[Flavour.ARDUPILOT].speed_limit.to_units(10.0) == pytest.approx(1000.0)  # cm/s
    with pytest.raises(ValueError, match="unknown autopilot flavour 'inav'; known: px4, ardupilot"):
        profile_for("inav")
    with pytest.raises(ValueError, match="mode 'brake' does not exist for px4"):
        PROFILES[Flavour.PX4].mode(FlightMode.BRAKE)
    helptext = subprocess.run(
        [sys.executable, "-m", "uavctl", "run", "--help"], capture_output=True, text=True
    ).stdout
    assert "{" + ",".join(str(f) for f in PROFILES) + "}" in helptext


def test_refused_command_names_result(udp_port: int, make_fake) -> None:
    make_fake(udp_port, refuse={mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: mavlink2.MAV_RESULT_DENIED})
    with _open(udp_port) as link, pytest.raises(CommandRefusedError) as err:
        arm(link)
    assert "MAV_RESULT_DENIED" in str(err.value) and "MAV_CMD_COMPONENT_ARM_DISARM" in str(
        err.value
    )
    assert err.value.result_name == "MAV_RESULT_DENIED"


def test_unacked_command_retries_then_times_out(udp_port: int, make_fake) -> None:
    fake = make_fake(udp_port, ignore_commands={mavlink2.MAV_CMD_NAV_LAND})
    with _open(udp_port) as link, pytest.raises(CommandTimeoutError, match="3 attempts"):
        land(link, timeout_s=0.3, attempts=3)
    sent = fake.commands_named(mavlink2.MAV_CMD_NAV_LAND)
    assert [c.confirmation for c in sent] == [0, 1, 2]


def test_in_progress_then_accepted(udp_port: int, make_fake) -> None:
    fake = make_fake(udp_port, in_progress_first={mavlink2.MAV_CMD_COMPONENT_ARM_DISARM})
    with _open(udp_port) as link:
        arm(link)  # IN_PROGRESS first: keeps waiting, returns on the ACCEPTED that follows
        link.wait_for(lambda s: s.armed, 3, "armed heartbeat")
    assert len(fake.commands_named(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM)) == 1  # no re-send


def test_px4_offboard_refused_without_setpoints(udp_port: int, make_fake) -> None:
    make_fake(udp_port, flavour="px4")
    with _open(udp_port) as link, pytest.raises(CommandRefusedError, match="MAV_RESULT_DENIED"):
        set_mode(link, FlightMode.POSITION)


def test_px4_take_off_sequence(udp_port: int, make_fake) -> None:
    fake = make_fake(udp_port, flavour="px4")
    with _open(udp_port) as link, SetpointStreamer(rate_hz=20) as streamer:
        plans = take_off([link], streamer, altitude_m=15.0, timeout_s=8)
        state = link.state()
        assert plans[0].launched and state.armed and state.down_m == pytest.approx(-15.0, abs=1.0)
        assert fake.custom_mode == px4_custom_mode(6)
        # setpoints came before arming, and arming before OFFBOARD
        first_setpoint = fake.setpoints[0]
        assert first_setpoint.type_mask == POSITION_ONLY_MASK
        assert first_setpoint.coordinate_frame == mavlink2.MAV_FRAME_LOCAL_NED
        cmds = [c.command for c in fake.commands]
        assert cmds.index(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM) < cmds.index(
            mavlink2.MAV_CMD_DO_SET_MODE
        )
        # then the controller moves it, and can hold
        streamer.set_target(link, PositionTarget(30.0, -10.0, -20.0, yaw_deg=90.0))
        link.wait_for(lambda s: abs(s.north_m - 30.0) < 0.5, 5, "move north")
        assert fake.setpoints[-1].type_mask == POSITION_YAW_MASK
        streamer.clear(link)
        hold(link)
        assert fake.custom_mode == px4_custom_mode(4, 3)


def test_ardupilot_take_off_sequence(udp_port: int, make_fake) -> None:
    fake = make_fake(udp_port, flavour="ardupilot")
    with _open(udp_port) as link, SetpointStreamer(rate_hz=20) as streamer:
        assert link.state().flavour is Flavour.ARDUPILOT
        take_off([link], streamer, altitude_m=12.0, timeout_s=8)
        cmds = [c.command for c in fake.commands]
        assert cmds[:3] == [
            mavlink2.MAV_CMD_DO_SET_MODE,
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
            mavlink2.MAV_CMD_NAV_TAKEOFF,
        ]
        assert fake.commands[2].param7 == pytest.approx(12.0)
        assert fake.custom_mode == 4  # GUIDED
        assert link.state().down_m == pytest.approx(-12.0, abs=1.0)
        assert streamer.target(link) == PositionTarget(0.0, 0.0, -12.0)


def test_airborne_vehicle_is_not_rearmed(udp_port: int, make_fake) -> None:
    fake = make_fake(udp_port, flavour="ardupilot", airborne_alt_m=25.0)
    with _open(udp_port) as link, SetpointStreamer(rate_hz=20) as streamer:
        link.wait_for(lambda s: s.landed_state == mavlink2.MAV_LANDED_STATE_IN_AIR, 3, "in air")
        plans = take_off([link], streamer, altitude_m=25.0, timeout_s=5)
    assert not plans[0].launched
    cmds = [c.command for c in fake.commands]
    assert mavlink2.MAV_CMD_COMPONENT_ARM_DISARM not in cmds
    assert mavlink2.MAV_CMD_NAV_TAKEOFF not in cmds


def test_single_setpoint_fields(udp_port: int, make_fake) -> None:
    fake = make_fake(udp_port, system_id=5)
    with _open(udp_port) as link:
        send_position_target_local_ned(link, 1.5, -2.5, -30.0, yaw_deg=180.0)
        deadline = time.monotonic() + 3
        while not fake.setpoints:
            assert time.monotonic() < deadline
            time.sleep(0.02)
    sp = fake.setpoints[0]
    assert (sp.x, sp.y, sp.z) == pytest.approx((1.5, -2.5, -30.0))
    assert sp.yaw == pytest.approx(3.14159265, abs=1e-5) and sp.target_system == 5
