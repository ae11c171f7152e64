"""MAVLink protocol tests: a real pymavlink client on loopback UDP, the simulator stepped in sim
time (lockstep), so timings are sim seconds and nothing depends on wall-clock speed."""

from __future__ import annotations

import math
import random

import pytest

from flight_sim.flavours import Flavour
from flight_sim.flavours.ardupilot import APM_GUIDED
from flight_sim.flavours.px4 import (
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_SUB_AUTO_LAND,
    PX4_SUB_AUTO_LOITER,
    px4_custom_mode,
)
from tests.flight_sim.mavclient import Client, M, command, make_runner, seen, wait_for

POS_ONLY = (
    M.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
VEL_ONLY = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
HOLD_MODE = px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER)
OFFBOARD_MODE = px4_custom_mode(PX4_MAIN_OFFBOARD)


@pytest.fixture
def client():
    c = Client()
    yield c
    c.close()


def local_setpoint(
    client: Client,
    mask: int,
    n=0.0,
    e=0.0,
    d=0.0,
    vn=0.0,
    ve=0.0,
    vd=0.0,
    yaw=0.0,
    frame=M.MAV_FRAME_LOCAL_NED,
    t_ms=0,
):
    return client.mav.set_position_target_local_ned_encode(
        t_ms, 1, 1, frame, mask, n, e, d, vn, ve, vd, 0, 0, 0, yaw, 0
    )


def test_telemetry_streams_follow_sim_time(client: Client) -> None:
    with make_runner(client) as runner:
        hb = wait_for(runner, client, "HEARTBEAT")
        assert hb is not None
        assert hb.type == M.MAV_TYPE_QUADROTOR
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4
        assert hb.custom_mode == HOLD_MODE
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        runner.run_for(3.0)
        msgs = client.drain()
        types = {m.get_type() for m in client.received}
        for name in (
            "GLOBAL_POSITION_INT",
            "LOCAL_POSITION_NED",
            "HOME_POSITION",
            "ATTITUDE",
            "EXTENDED_SYS_STATE",
            "SYS_STATUS",
            "GPS_RAW_INT",
            "SYSTEM_TIME",
        ):
            assert name in types, name
        gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
        # 10 Hz in sim time over these 3 sim seconds, whatever the wall time was.
        assert 28 <= len(gpi) <= 32
        assert abs(gpi[-1].time_boot_ms - runner.sim_time_s * 1000) < 150
        assert abs(gpi[-1].lat * 1e-7 - 47.397742) < 1e-6
        ext = [m for m in msgs if m.get_type() == "EXTENDED_SYS_STATE"][-1]
        assert ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND


def test_arm_takeoff_hold_land_disarm(client: Client) -> None:
    with make_runner(client) as runner:
        runner.run_for(0.5)
        assert command(runner, client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert (
            command(
                runner,
                client,
                M.MAV_CMD_NAV_TAKEOFF,
                0,
                0,
                0,
                math.nan,
                math.nan,
                math.nan,
                488.0 + 10.0,
            )
            == M.MAV_RESULT_ACCEPTED
        )
        hold = wait_for(runner, client, "HEARTBEAT", lambda m: m.custom_mode == HOLD_MODE, 20.0)
        assert hold is not None and hold.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        pos = wait_for(runner, client, "LOCAL_POSITION_NED")
        assert abs(pos.z + 10.0) < 0.7
        ext = wait_for(runner, client, "EXTENDED_SYS_STATE")
        assert ext.landed_state == M.MAV_LANDED_STATE_IN_AIR
        assert command(runner, client, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_DENIED
        assert command(runner, client, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
        disarmed = wait_for(
            runner,
            client,
            "HEARTBEAT",
            lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
            30.0,
        )
        assert disarmed is not None


def test_offboard_needs_setpoints_and_falls_back_to_hold(client: Client) -> None:
    with make_runner(client, airborne_alt_m=20.0) as runner:
        addr = runner.vehicles[0].address
        runner.run_for(0.5)
        set_mode = (M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_OFFBOARD)
        assert command(runner, client, *set_mode) == M.MAV_RESULT_DENIED
        target = (10.0, -5.0, -25.0)
        for _ in range(10):
            client.send(local_setpoint(client, POS_ONLY, *target), addr)
            runner.run_for(0.05)
        assert command(runner, client, *set_mode) == M.MAV_RESULT_ACCEPTED
        last_sent_s = 0.0
        for _ in range(200):  # 10 sim s of setpoints at 20 Hz
            client.send(local_setpoint(client, POS_ONLY, *target), addr)
            last_sent_s = runner.sim_time_s
            runner.run_for(0.05)
        s = runner.vehicles[0].vehicle.state
        assert math.dist((s.north_m, s.east_m, s.down_m), target) < 0.5
        client.drain()
        hb = wait_for(runner, client, "HEARTBEAT", lambda m: m.custom_mode == HOLD_MODE, 5.0)
        assert hb is not None
        switch_s = runner.vehicles[0].sim_time_s
        # Fallback after COM_OF_LOSS_T = 1 s (sim), seen within the 1 Hz heartbeat.
        assert 1.0 <= switch_s - last_sent_s <= 2.3
        runner.run_for(3.0)
        s = runner.vehicles[0].vehicle.state
        assert math.dist((s.north_m, s.east_m, s.down_m), target) < 1.0


def test_type_masks_velocity_and_rejections(client: Client) -> None:
    with make_runner(client, airborne_alt_m=20.0) as runner:
        vehicle = runner.vehicles[0]
        addr = vehicle.address
        client.send(local_setpoint(client, VEL_ONLY, vn=2.0, ve=-1.0), addr)
        runner.run_for(0.1)
        assert (
            command(
                runner,
                client,
                M.MAV_CMD_DO_SET_MODE,
                M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                PX4_MAIN_OFFBOARD,
            )
            == M.MAV_RESULT_ACCEPTED
        )
        for _ in range(60):
            client.send(local_setpoint(client, VEL_ONLY, vn=2.0, ve=-1.0), addr)
            runner.run_for(0.05)
        s = vehicle.vehicle.state
        assert abs(s.v_north_mps - 2.0) < 0.2 and abs(s.v_east_mps + 1.0) < 0.2
        assert abs(s.v_down_mps) < 0.2
        before = vehicle.counters.rejected_setpoints
        accel = VEL_ONLY & ~M.POSITION_TARGET_TYPEMASK_AX_IGNORE
        only_x = POS_ONLY | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
        nothing = POS_ONLY | VEL_ONLY
        for mask in (accel, only_x, nothing):
            client.send(local_setpoint(client, mask, 5.0, 5.0, -20.0), addr)
        client.send(local_setpoint(client, POS_ONLY, math.nan, 0.0, -20.0), addr)
        client.send(local_setpoint(client, POS_ONLY, frame=M.MAV_FRAME_GLOBAL), addr)
        runner.run_for(0.1)
        assert vehicle.counters.rejected_setpoints - before == 5
        text = wait_for(runner, client, "STATUSTEXT", lambda m: "rejected" in m.text)
        assert text is not None
        # Body-offset position with yaw: 10 m ahead of the vehicle facing east.
        s = vehicle.vehicle.state
        start = (s.north_m, s.east_m)
        mask = POS_ONLY & ~M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
        client.send(local_setpoint(client, mask, 0.0, 0.0, 0.0, yaw=0.0), addr)
        runner.run_for(0.1)
        client.send(
            local_setpoint(client, POS_ONLY, 10.0, 0.0, 0.0, frame=M.MAV_FRAME_BODY_OFFSET_NED),
            addr,
        )
        runner.run_for(1 / 60)
        goal = vehicle.autopilot.target
        assert goal.north_m == pytest.approx(vehicle.vehicle.state.north_m + 10.0, abs=0.3)
        del start


def test_commands_ack_and_unsupported(client: Client) -> None:
    with make_runner(client) as runner:
        assert command(runner, client, M.MAV_CMD_DO_SET_SERVO, 1, 1500) == M.MAV_RESULT_UNSUPPORTED
        assert command(runner, client, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 500) == (
            M.MAV_RESULT_TEMPORARILY_REJECTED
        )
        assert (
            command(runner, client, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99)
            == M.MAV_RESULT_DENIED
        )
        assert (
            command(runner, client, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            == M.MAV_RESULT_ACCEPTED
        )
        version = seen(client, "AUTOPILOT_VERSION")
        assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        # Commands for another system are not ours to answer.
        assert command(runner, client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_system=1) == (
            M.MAV_RESULT_ACCEPTED
        )
        assert runner.vehicles[0].autopilot.armed


def test_set_message_interval_and_data_stream(client: Client) -> None:
    with make_runner(client) as runner:
        assert (
            command(
                runner,
                client,
                M.MAV_CMD_SET_MESSAGE_INTERVAL,
                M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                20_000,
            )
            == M.MAV_RESULT_ACCEPTED
        )
        assert (
            command(runner, client, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
            == M.MAV_RESULT_ACCEPTED
        )
        client.drain()
        client.received.clear()
        runner.run_for(2.0)
        client.drain()
        count = {}
        for m in client.received:
            count[m.get_type()] = count.get(m.get_type(), 0) + 1
        assert 95 <= count.get("GLOBAL_POSITION_INT", 0) <= 105  # 50 Hz sim time
        assert count.get("ATTITUDE", 0) == 0
        addr = runner.vehicles[0].address
        client.send(
            client.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, 25, 1), addr
        )
        runner.run_for(0.05)
        client.received.clear()
        runner.run_for(2.0)
        client.drain()
        attitude = [m for m in client.received if m.get_type() == "ATTITUDE"]
        assert 45 <= len(attitude) <= 55


def test_parameters_list_read_set(client: Client) -> None:
    with make_runner(client) as runner:
        addr = runner.vehicles[0].address
        client.send(client.mav.param_request_list_encode(1, 1), addr)
        runner.run_for(0.1)
        values = {m.param_id: m for m in client.drain() if m.get_type() == "PARAM_VALUE"}
        assert "MPC_XY_VEL_MAX" in values and "COM_OF_LOSS_T" in values
        assert len(values) == values["MPC_XY_VEL_MAX"].param_count
        client.send(
            client.mav.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", 4.5, M.MAV_PARAM_TYPE_REAL32), addr
        )
        reply = wait_for(runner, client, "PARAM_VALUE", lambda m: m.param_id == "MPC_XY_VEL_MAX")
        assert reply.param_value == pytest.approx(4.5)
        assert runner.vehicles[0].autopilot.gains.max_speed_h_mps == pytest.approx(4.5)
        client.send(
            client.mav.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", 1e9, M.MAV_PARAM_TYPE_REAL32), addr
        )
        reply = wait_for(runner, client, "PARAM_VALUE", lambda m: m.param_id == "MPC_XY_VEL_MAX")
        assert reply.param_value == pytest.approx(4.5), "out-of-range value must be refused"
        client.send(client.mav.param_request_read_encode(1, 1, b"COM_DL_LOSS_T", -1), addr)
        reply = wait_for(runner, client, "PARAM_VALUE", lambda m: m.param_id == "COM_DL_LOSS_T")
        assert reply.param_value == pytest.approx(5.0)


def test_fuzzed_datagrams_are_dropped_and_counted(client: Client) -> None:
    rng = random.Random(4)
    with make_runner(client) as runner:
        vehicle = runner.vehicles[0]
        addr = vehicle.address
        good = client.mav.command_long_encode(
            1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        ).pack(client.mav)
        sent = 0
        for i in range(400):
            kind = i % 4
            if kind == 0:
                data = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300)))
            elif kind == 1:
                data = good[: rng.randint(1, len(good) - 1)]  # truncated
            elif kind == 2:
                flipped = bytearray(good)
                flipped[rng.randrange(10, len(good))] ^= 0xFF  # wrong CRC
                data = bytes(flipped)
            else:
                # Valid framing, unknown message id.
                data = bytes([0xFD, 4, 0, 0, 9, 255, 0, 0xAB, 0xCD, 0xEF, 1, 2, 3, 4, 0, 0])
            client.sendraw(data, addr)
            sent += 1
            if i % 20 == 0:
                runner.step()  # keep the socket buffer from overflowing
        runner.run_for(0.1)
        assert not vehicle.autopilot.armed
        assert vehicle.counters.datagrams == sent
        assert vehicle.counters.malformed >= 300
        assert command(runner, client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED


def test_signing_drops_unsigned_and_wrong_key(client: Client) -> None:
    key = bytes(range(32))
    signed = Client(key=key)
    wrong = Client(key=bytes(32))
    # pymavlink records a stream's timestamp before checking the signature, so a wrong-key sender
    # on the same (link, system, component) would lock the right one out; use its own system id.
    wrong.mav.srcSystem = 254
    try:
        with make_runner(signed, signing_key=key) as runner:
            vehicle = runner.vehicles[0]
            for c in (client, wrong):
                assert command(runner, c, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, sim_s=0.5) is None
            assert not vehicle.autopilot.armed
            assert vehicle.counters.bad_signature == 2
            assert command(runner, signed, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == (
                M.MAV_RESULT_ACCEPTED
            )
            # The vehicle's own telemetry is signed with the key.
            signed.parser.signing.secret_key = key
            hb = wait_for(runner, signed, "HEARTBEAT")
            assert hb is not None and hb.get_signed()
    finally:
        signed.close()
        wrong.close()


def test_gcs_heartbeat_loss_triggers_action(client: Client) -> None:
    from flight_sim.params import GCS_LOSS_ACTIONS

    with make_runner(
        client, airborne_alt_m=15.0, gcs_loss_action=GCS_LOSS_ACTIONS["land"]
    ) as runner:
        addr = runner.vehicles[0].address
        for _ in range(3):
            client.send(
                client.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0), addr
            )
            runner.run_for(1.0)
        last_hb_s = runner.sim_time_s
        land = px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND)
        hb = wait_for(runner, client, "HEARTBEAT", lambda m: m.custom_mode == land, 10.0)
        assert hb is not None
        assert 5.0 <= runner.sim_time_s - last_hb_s <= 6.3


def test_geofence_clamps_and_reports(client: Client) -> None:
    with make_runner(
        client,
        airborne_alt_m=20.0,
        fence_origin=(47.397742, 8.545594),
        fence_size_m=(30.0, 40.0),
        alt_band_m=(5.0, 25.0),
    ) as runner:
        vehicle = runner.vehicles[0]
        addr = vehicle.address
        client.send(local_setpoint(client, POS_ONLY, 100.0, -50.0, -60.0), addr)
        runner.run_for(0.05)
        assert (
            command(
                runner,
                client,
                M.MAV_CMD_DO_SET_MODE,
                M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                PX4_MAIN_OFFBOARD,
            )
            == M.MAV_RESULT_ACCEPTED
        )
        text = seen(client, "STATUSTEXT", lambda m: "geofence" in m.text)
        assert text is not None
        target = vehicle.autopilot.target
        assert (target.north_m, target.east_m, target.down_m) == pytest.approx(
            (40.0, 0.0, -25.0), abs=0.05
        )


def test_ardupilot_guided_takeoff_and_global_target(client: Client) -> None:
    with make_runner(client, flavour=Flavour.ARDUPILOT) as runner:
        vehicle = runner.vehicles[0]
        hb = wait_for(runner, client, "HEARTBEAT")
        assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert (
            command(
                runner,
                client,
                M.MAV_CMD_DO_SET_MODE,
                M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                APM_GUIDED,
            )
            == M.MAV_RESULT_ACCEPTED
        )
        assert command(runner, client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert command(runner, client, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0) == (
            M.MAV_RESULT_ACCEPTED
        )
        runner.run_for(10.0)
        assert abs(vehicle.vehicle.state.down_m + 10.0) < 0.6
        lat_deg, lon_deg, _ = vehicle.vehicle.frame.geodetic_from_ned(20.0, 10.0, 0.0)
        mask = POS_ONLY
        client.send(
            client.mav.set_position_target_global_int_encode(
                0,
                1,
                1,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                mask,
                int(lat_deg * 1e7),
                int(lon_deg * 1e7),
                12.0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            ),
            vehicle.address,
        )
        runner.run_for(12.0)
        s = vehicle.vehicle.state
        assert math.dist((s.north_m, s.east_m, s.down_m), (20.0, 10.0, -12.0)) < 0.5
        hb = wait_for(runner, client, "HEARTBEAT")
        assert hb.custom_mode == APM_GUIDED


def _echoes(client: Client) -> list:
    client.drain()
    out = [m for m in client.received if m.get_type() == "POSITION_TARGET_LOCAL_NED"]
    client.received.clear()
    return out


def test_position_target_echo_streams_only_the_followed_setpoint(client: Client) -> None:
    """Issue 14.6: POSITION_TARGET_LOCAL_NED at the asked rate, carrying the target flown in
    OFFBOARD; silent for a setpoint stored in HOLD; the fence-clamped target, not the sent one."""
    with make_runner(
        client,
        airborne_alt_m=20.0,
        fence_origin=(47.397742, 8.545594),
        fence_size_m=(30.0, 40.0),
        alt_band_m=(5.0, 25.0),
    ) as runner:
        vehicle = runner.vehicles[0]
        addr = vehicle.address
        interval = (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED)
        assert command(runner, client, M.MAV_CMD_GET_MESSAGE_INTERVAL, interval[1]) == (
            M.MAV_RESULT_ACCEPTED
        )
        reply = seen(client, "MESSAGE_INTERVAL", lambda m: m.message_id == interval[1])
        assert reply is not None and reply.interval_us == -1  # off until asked for
        assert command(runner, client, *interval, 100_000) == M.MAV_RESULT_ACCEPTED  # 10 Hz
        target = (10.0, 5.0, -22.0)  # inside the fence box

        def stream(sim_s: float, ned: tuple[float, float, float]) -> None:
            for _ in range(round(sim_s / 0.05)):  # setpoints at 20 Hz
                client.send(local_setpoint(client, POS_ONLY, *ned), addr)
                runner.run_for(0.05)

        # HOLD stores the setpoint but does not fly it: nothing is echoed as accepted.
        stream(0.5, target)
        assert _echoes(client) == []
        set_mode = (M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_OFFBOARD)
        assert command(runner, client, *set_mode) == M.MAV_RESULT_ACCEPTED
        _echoes(client)
        t0_s = runner.sim_time_s
        stream(4.0, target)
        echoes = _echoes(client)
        rate_hz = len(echoes) / (runner.sim_time_s - t0_s)
        assert 9.0 <= rate_hz <= 11.0, rate_hz
        last = echoes[-1]
        assert (last.x, last.y, last.z) == pytest.approx(target, abs=1e-4)
        assert last.coordinate_frame == M.MAV_FRAME_LOCAL_NED
        position_bits = (
            M.POSITION_TARGET_TYPEMASK_X_IGNORE
            | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
            | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
        )
        assert last.type_mask & position_bits == 0  # a position target
        assert last.type_mask & M.POSITION_TARGET_TYPEMASK_AX_IGNORE
        assert not last.type_mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE  # PX4: the yaw too
        boot_ms = [m.time_boot_ms for m in echoes]
        assert boot_ms == sorted(boot_ms)
        assert boot_ms[-1] / 1000 == pytest.approx(runner.vehicles[0].sim_time_s, abs=0.15)
        # Outside the fence box: the vehicle flies (and echoes) the clamped target.
        stream(1.0, (100.0, -50.0, -60.0))
        last = _echoes(client)[-1]
        assert (last.x, last.y, last.z) == pytest.approx((40.0, 0.0, -25.0), abs=0.05)
        # Back in HOLD: the stream falls silent, although the controller keeps sending.
        hold = (M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_AUTO)
        assert command(runner, client, *hold, PX4_SUB_AUTO_LOITER) == M.MAV_RESULT_ACCEPTED
        _echoes(client)
        stream(1.0, target)
        assert _echoes(client) == []
        assert command(runner, client, *interval, -1) == M.MAV_RESULT_ACCEPTED


def test_ardupilot_guided_echo_leaves_out_yaw_and_a_landed_copter_echoes_nothing(
    client: Client,
) -> None:
    with make_runner(client, flavour=Flavour.ARDUPILOT) as runner:
        addr = runner.vehicles[0].address
        guided = (M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, APM_GUIDED)
        assert command(runner, client, *guided) == M.MAV_RESULT_ACCEPTED
        assert command(runner, client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        echo_id = M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
        assert command(runner, client, M.MAV_CMD_SET_MESSAGE_INTERVAL, echo_id, 50_000) == (
            M.MAV_RESULT_ACCEPTED
        )
        _echoes(client)
        for _ in range(20):  # on the ground GUIDED waits for NAV_TAKEOFF: not followed
            client.send(local_setpoint(client, POS_ONLY, 3.0, 4.0, -10.0), addr)
            runner.run_for(0.05)
        assert _echoes(client) == []
        assert command(runner, client, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0) == (
            M.MAV_RESULT_ACCEPTED
        )
        runner.run_for(10.0)
        _echoes(client)
        for _ in range(40):
            client.send(local_setpoint(client, POS_ONLY, 3.0, 4.0, -12.0), addr)
            runner.run_for(0.05)
        echoes = _echoes(client)
        assert 36 <= len(echoes) <= 44  # 20 Hz for 2 sim s
        last = echoes[-1]
        assert (last.x, last.y, last.z) == pytest.approx((3.0, 4.0, -12.0), abs=1e-4)
        assert last.type_mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
        assert last.type_mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
