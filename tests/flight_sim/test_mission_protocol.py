"""The mission protocol and the navigator: a pymavlink ground station on loopback UDP, the
simulator stepped in sim time (lockstep).

What is checked: upload / download / clear of mission, fence and rally plans in both flavours;
the vehicle's re-requests and give-up on a silent ground station (mavlink.io: 250 ms, 5 retries)
and on out-of-sequence items, with the old plan kept; bad fence plans refused; missions flown in
PX4 AUTO.MISSION and ArduPilot AUTO with MISSION_ITEM_REACHED / MISSION_CURRENT; an uploaded
fence enforced with the flavour's fence action; PX4's DO_ORBIT.
"""

from __future__ import annotations

import itertools
import math

import pytest

from flight_sim.flavours import Flavour
from flight_sim.flavours.ardupilot import APM_AUTO
from flight_sim.flavours.px4 import PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION, px4_custom_mode
from flight_sim.mission_protocol import ITEM_TIMEOUT_S, MAX_RETRIES
from flight_sim.modes import Mode
from tests.flight_sim.mavclient import Client, M, command, make_runner, wait_for
from tests.flight_sim.missionclient import Item, download, item_msg, upload

MISSION = M.MAV_MISSION_TYPE_MISSION
FENCE = M.MAV_MISSION_TYPE_FENCE
RALLY = M.MAV_MISSION_TYPE_RALLY


@pytest.fixture
def client():
    c = Client()
    yield c
    c.close()


def geo(runner, north_m: float, east_m: float) -> tuple[float, float]:
    lat, lon, _ = runner.vehicles[0].vehicle.frame.geodetic_from_ned(north_m, east_m, 0.0)
    return lat, lon


def square_fence(runner, half_m: float, inclusion: bool = True) -> list[Item]:
    cmd = (
        M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
        if inclusion
        else M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
    )
    corners = [(-half_m, -half_m), (-half_m, half_m), (half_m, half_m), (half_m, -half_m)]
    return [
        Item(cmd, *geo(runner, n, e), 0.0, (4.0, 0, 0, 0), M.MAV_FRAME_GLOBAL_INT)
        for n, e in corners
    ]


@pytest.mark.parametrize("flavour", [Flavour.PX4, Flavour.ARDUPILOT])
def test_upload_download_clear_every_plan_type(client: Client, flavour: Flavour) -> None:
    with make_runner(client, flavour=flavour) as runner:
        mission = [
            Item(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 10.0),
            Item(M.MAV_CMD_NAV_WAYPOINT, *geo(runner, 20, 10), 12.0, (1.0, 3.0, 0, math.nan)),
            Item(M.MAV_CMD_DO_CHANGE_SPEED, params=(1, 4.0, -1, 0), frame=M.MAV_FRAME_MISSION),
            Item(M.MAV_CMD_NAV_LAND, 0, 0, 0),
        ]
        fence = [
            *square_fence(runner, 50.0),
            Item(M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, *geo(runner, 10, 10), 0, (5.0, 0, 0, 0)),
        ]
        rally = [Item(M.MAV_CMD_NAV_RALLY_POINT, *geo(runner, -5, 5), 15.0)]
        for plan, kind in ((mission, MISSION), (fence, FENCE), (rally, RALLY)):
            assert upload(runner, client, plan, kind) == M.MAV_MISSION_ACCEPTED
        for plan, kind in ((mission, MISSION), (fence, FENCE), (rally, RALLY)):
            got = download(runner, client, kind)
            assert [m.command for m in got] == [it.command for it in plan]
            assert [m.x for m in got] == [round(it.lat_deg * 1e7) for it in plan]
            assert [m.z for m in got] == pytest.approx([it.alt_m for it in plan])
            if kind == MISSION:
                assert got[1].param1 == plan[1].params[0]
        # The fence plan is live: 5 zones of which 1 exclusion -> (0, 0) is inside, (10, 10) not.
        fence_guard = runner.vehicles[0].fence
        assert fence_guard.allows(0.0, 0.0) and not fence_guard.allows(10.0, 10.0)
        assert not fence_guard.allows(80.0, 0.0)
        # Clear one type, then all.
        v = runner.vehicles[0]
        client.send(client.mav.mission_clear_all_encode(1, 1, RALLY), v.address)
        ack = wait_for(runner, client, "MISSION_ACK", lambda m: m.mission_type == RALLY)
        assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
        assert download(runner, client, RALLY) == []
        assert len(download(runner, client, MISSION)) == len(mission)
        client.send(client.mav.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_ALL), v.address)
        assert wait_for(runner, client, "MISSION_ACK") is not None
        assert download(runner, client, MISSION) == [] and download(runner, client, FENCE) == []
        assert fence_guard.allows(80.0, 0.0)  # no fence any more


def test_vehicle_re_requests_then_gives_up_and_keeps_the_old_plan(client: Client) -> None:
    with make_runner(client) as runner:
        v = runner.vehicles[0]
        v.missions.clock = lambda: runner.sim_time_s  # protocol timeouts in lockstep time
        old = [Item(M.MAV_CMD_NAV_WAYPOINT, *geo(runner, 5, 5), 10.0)]
        assert upload(runner, client, old) == M.MAV_MISSION_ACCEPTED
        client.received.clear()
        client.send(client.mav.mission_count_encode(1, 1, 3, MISSION), v.address)
        runner.run_for(ITEM_TIMEOUT_S * (MAX_RETRIES + 3))
        client.drain()
        requests = [m for m in client.received if m.get_type() == "MISSION_REQUEST_INT"]
        acks = [m for m in client.received if m.get_type() == "MISSION_ACK"]
        assert [m.seq for m in requests] == [0] * (1 + MAX_RETRIES)
        assert [a.type for a in acks] == [M.MAV_MISSION_OPERATION_CANCELLED]
        got = download(runner, client, MISSION)
        assert [(m.command, m.x) for m in got] == [(old[0].command, round(old[0].lat_deg * 1e7))]

        # Out of sequence: item 1 first is dropped and item 0 asked for again.
        new = [Item(M.MAV_CMD_NAV_WAYPOINT, *geo(runner, n, 0), 10.0) for n in (1, 2)]
        client.received.clear()
        client.send(client.mav.mission_count_encode(1, 1, 2, MISSION), v.address)
        assert wait_for(runner, client, "MISSION_REQUEST_INT", lambda m: m.seq == 0) is not None
        client.send(item_msg(client, 1, new[1], MISSION), v.address)
        again = wait_for(runner, client, "MISSION_REQUEST_INT", lambda m: m.seq == 0, 0.2)
        assert again is not None
        assert upload(runner, client, new) == M.MAV_MISSION_ACCEPTED
        assert len(download(runner, client, MISSION)) == 2


def test_bad_plans_are_refused_and_change_nothing(client: Client) -> None:
    with make_runner(client) as runner:
        good = square_fence(runner, 30.0)
        assert upload(runner, client, good, FENCE) == M.MAV_MISSION_ACCEPTED
        two_vertices = [
            Item(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, *geo(runner, n, 0), 0,
                 (2.0, 0, 0, 0), M.MAV_FRAME_GLOBAL_INT)
            for n in (0, 10)
        ]  # fmt: skip
        assert upload(runner, client, two_vertices, FENCE) == M.MAV_MISSION_INVALID_PARAM1
        circle = [Item(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, *geo(runner, 0, 0), 0, (0, 0, 0, 0))]
        assert upload(runner, client, circle, FENCE) == M.MAV_MISSION_INVALID_PARAM1
        assert len(download(runner, client, FENCE)) == 4
        # PX4 refuses what it cannot fly and frames it does not know.
        assert upload(runner, client, [Item(M.MAV_CMD_NAV_LOITER_TURNS, 0, 0, 5)]) == (
            M.MAV_MISSION_UNSUPPORTED
        )
        local = [Item(M.MAV_CMD_NAV_WAYPOINT, 0, 0, 5, frame=M.MAV_FRAME_LOCAL_NED)]
        assert upload(runner, client, local) == M.MAV_MISSION_UNSUPPORTED_FRAME
        bad_lat = [Item(M.MAV_CMD_NAV_WAYPOINT, 95.0, 0, 5)]
        assert upload(runner, client, bad_lat) == M.MAV_MISSION_INVALID_PARAM5_X
        # No mission: AUTO.MISSION is refused.
        mode = px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION)
        result = command(runner, client, M.MAV_CMD_DO_SET_MODE, 1, PX4_MAIN_AUTO,
                         PX4_SUB_AUTO_MISSION)  # fmt: skip
        assert result == M.MAV_RESULT_DENIED and mode


def reached_log(client: Client) -> list[int]:
    return [m.seq for m in client.received if m.get_type() == "MISSION_ITEM_REACHED"]


def test_px4_flies_a_mission_in_auto_mission(client: Client) -> None:
    with make_runner(client) as runner:
        v = runner.vehicles[0]
        wp1, wp2, land = geo(runner, 30, 0), geo(runner, 30, 25), geo(runner, 10, 25)
        mission = [
            Item(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 12.0),
            Item(M.MAV_CMD_NAV_WAYPOINT, *wp1, 12.0, (0.0, 3.0, 0, math.nan)),
            Item(M.MAV_CMD_DO_CHANGE_SPEED, params=(1, 3.0, -1, 0), frame=M.MAV_FRAME_MISSION),
            Item(M.MAV_CMD_NAV_LOITER_TIME, *wp2, 15.0, (4.0, 0, 0, math.nan)),
            Item(M.MAV_CMD_NAV_LAND, *land, 0.0),
        ]
        assert upload(runner, client, mission) == M.MAV_MISSION_ACCEPTED
        assert command(runner, client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        result = command(runner, client, M.MAV_CMD_DO_SET_MODE, 1, PX4_MAIN_AUTO,
                         PX4_SUB_AUTO_MISSION)  # fmt: skip
        assert result == M.MAV_RESULT_ACCEPTED
        hb = wait_for(runner, client, "HEARTBEAT")
        assert hb.custom_mode == px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION)
        client.received.clear()
        closest_wp1 = math.inf
        loiter_start_s = None
        loiter_end_s = None
        for _ in range(int(150 / 0.5)):
            runner.run_for(0.5)
            client.drain()
            s = v.vehicle.state
            closest_wp1 = min(closest_wp1, math.hypot(s.north_m - 30, s.east_m))
            seqs = reached_log(client)
            if 3 in seqs and loiter_end_s is None:
                loiter_end_s = runner.sim_time_s
            if 2 in seqs and loiter_start_s is None:
                loiter_start_s = runner.sim_time_s
            if not v.autopilot.armed and 4 in seqs:
                break
        assert reached_log(client) == [0, 1, 2, 3, 4]
        assert closest_wp1 <= 3.0  # acceptance radius honoured ...
        s = v.vehicle.state
        assert s.on_ground and not v.autopilot.armed
        assert math.hypot(s.north_m - 10, s.east_m - 25) < 1.5  # ... and landed at the land item
        assert v.autopilot.gains.max_speed_h_mps == 3.0  # DO_CHANGE_SPEED
        # NAV_LOITER_TIME: 4 s held after arrival (+ the flight from wp1 at 3 m/s, 25 m).
        assert loiter_end_s - loiter_start_s >= 4.0 + 25.0 / 3.0 - 1.0
        currents = [m.seq for m in client.received if m.get_type() == "MISSION_CURRENT"]
        assert {1, 2, 3, 4} <= set(currents)


def test_ardupilot_auto_skips_home_item_and_returns_to_launch(client: Client) -> None:
    with make_runner(client, flavour=Flavour.ARDUPILOT) as runner:
        v = runner.vehicles[0]
        home = v.vehicle.home
        mission = [
            Item(M.MAV_CMD_NAV_WAYPOINT, home.lat_deg, home.lon_deg, home.alt_m,
                 frame=M.MAV_FRAME_GLOBAL_INT),  # ArduPilot's item 0: home
            Item(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 10.0),
            Item(M.MAV_CMD_NAV_WAYPOINT, *geo(runner, -20, 15), 10.0),
            Item(M.MAV_CMD_NAV_RETURN_TO_LAUNCH),
        ]  # fmt: skip
        assert upload(runner, client, mission) == M.MAV_MISSION_ACCEPTED
        assert command(runner, client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        client.send(client.mav.set_mode_encode(1, 1, APM_AUTO), v.address)
        runner.run_for(0.5)
        assert v.mode is Mode.MISSION
        client.received.clear()
        closest_m = math.inf
        for _ in range(400):
            runner.run_for(0.5)
            client.drain()
            s = v.vehicle.state
            closest_m = min(closest_m, math.hypot(s.north_m + 20, s.east_m - 15))
            if not v.autopilot.armed:
                break
        assert closest_m < 2.0  # the waypoint was flown
        assert reached_log(client) == [1, 2, 3]
        s = v.vehicle.state
        assert s.on_ground and math.hypot(s.north_m, s.east_m) < 1.5


@pytest.mark.parametrize(
    ("flavour", "expected"), [(Flavour.PX4, Mode.HOLD), (Flavour.ARDUPILOT, Mode.RTL)]
)
def test_uploaded_fence_is_enforced_with_the_fence_action(
    client: Client, flavour: Flavour, expected: Mode
) -> None:
    with make_runner(client, flavour=flavour, airborne_alt_m=10.0) as runner:
        v = runner.vehicles[0]
        assert upload(runner, client, square_fence(runner, 25.0), FENCE) == M.MAV_MISSION_ACCEPTED
        # A reposition target outside the fence is refused outright.
        lat, lon = geo(runner, 60, 0)
        nan = math.nan
        result = command(runner, client, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, nan, lat, lon,
                         v.vehicle.home.alt_m + 10)  # fmt: skip
        assert result == M.MAV_RESULT_DENIED
        # A velocity setpoint stream that carries it out: breach -> the fence action.
        mask = (
            M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
            | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        )  # fmt: skip

        def push() -> None:
            client.send(
                client.mav.set_position_target_local_ned_encode(
                    0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, 4.0, 0, 0, 0, 0, 0, 0, 0
                ),
                v.address,
            )

        push()
        runner.run_for(0.1)
        tracking = Mode.OFFBOARD if flavour is Flavour.PX4 else Mode.GUIDED
        assert v.set_mode(tracking)
        for _ in range(200):
            push()
            runner.run_for(0.1)
            client.drain()  # keep the socket buffer from overflowing
            if v.mode is not tracking:
                break
        assert v.mode is expected
        assert v.fence.breaches == 1
        client.drain()
        texts = [m.text for m in client.received if m.get_type() == "STATUSTEXT"]
        assert any("geofence breached" in t for t in texts), texts
        runner.run_for(20.0)  # (RTL climbs to RTL_RETURN_ALT first)
        s = v.vehicle.state
        if expected is Mode.HOLD:
            assert 25.0 <= s.north_m < 32.0  # stopped just past the north edge
        else:
            assert s.north_m < 20.0  # back inside, on its way home


def test_px4_do_orbit_circles_the_centre(client: Client) -> None:
    with make_runner(client, airborne_alt_m=15.0) as runner:
        v = runner.vehicles[0]
        lat, lon = geo(runner, 0, 20)
        nan = math.nan
        result = command(runner, client, M.MAV_CMD_DO_ORBIT, 10.0, 2.0, 0, nan, lat, lon, nan)
        assert result == M.MAV_RESULT_ACCEPTED
        assert v.mode is Mode.ORBIT
        runner.run_for(20.0)  # get onto the circle
        bearings = []
        radii = []
        for _ in range(30):
            runner.run_for(0.5)
            s = v.vehicle.state
            radii.append(math.hypot(s.north_m, s.east_m - 20))
            bearings.append(math.atan2(s.east_m - 20, s.north_m))
        assert max(abs(r - 10.0) for r in radii) < 1.0
        swept = sum(
            (b2 - b1 + math.pi) % (2 * math.pi) - math.pi for b1, b2 in itertools.pairwise(bearings)
        )
        # Positive radius: clockwise from above (bearing grows); 2 m/s on r = 10 m for 14.5 s.
        assert swept == pytest.approx(2.0 / 10.0 * 14.5, rel=0.15)
        assert abs(v.vehicle.state.down_m + 15.0) < 0.5
        assert command(runner, client, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
        assert v.mode is Mode.RTL


def test_ardupilot_has_no_do_orbit(client: Client) -> None:
    with make_runner(client, flavour=Flavour.ARDUPILOT, airborne_alt_m=15.0) as runner:
        result = command(runner, client, M.MAV_CMD_DO_ORBIT, 10.0, 2.0, 0, 0, 0, 0, 0)
        assert result == M.MAV_RESULT_UNSUPPORTED


def test_fence_altitude_limit_parameter(client: Client) -> None:
    with make_runner(client, airborne_alt_m=10.0) as runner:
        v = runner.vehicles[0]
        client.send(
            client.mav.param_set_encode(1, 1, b"GF_MAX_VER_DIST", 15.0, M.MAV_PARAM_TYPE_REAL32),
            v.address,
        )
        reply = wait_for(runner, client, "PARAM_VALUE", lambda m: m.param_id == "GF_MAX_VER_DIST")
        assert reply is not None and reply.param_value == 15.0
        lat, lon = geo(runner, 0, 0)
        nan = math.nan
        # Climb with DO_REPOSITION to 30 m above home: the fence stops it near 15 m.
        result = command(runner, client, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, nan, lat, lon,
                         v.vehicle.home.alt_m + 30.0)  # fmt: skip
        assert result == M.MAV_RESULT_ACCEPTED
        runner.run_for(20.0)
        assert v.mode is Mode.HOLD and v.fence.breaches == 1
        assert 15.0 < -v.vehicle.state.down_m < 18.0
