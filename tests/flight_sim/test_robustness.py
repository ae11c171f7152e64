"""Essential streams cannot be silenced, and fuzzed datagrams never take a vehicle away.

Real UDP on loopback, the simulator stepped in sim time (lockstep). The fuzz test sends, per
seed, FUZZ_DATAGRAMS datagrams mixing random bytes, bit-flipped valid packets and well-formed
messages with random fields (commands drawn mostly from the ones the vehicle supports, message
ids for SET_MESSAGE_INTERVAL from the low ids where HEARTBEAT is), then checks that nothing raised
out of the simulator, and that a fresh client on a new socket still discovers the vehicle by its
heartbeat and flies it (land whatever the fuzz left, arm, take off, hop, hold).
"""

from __future__ import annotations

import math
import random

import pytest

from flight_sim.flavours import Flavour
from flight_sim.runner import Runner
from tests.flight_sim.mavclient import Client, M, command, make_runner, wait_for

FUZZ_SEEDS = (1, 2, 3)
FUZZ_DATAGRAMS = 10_000
BURST = 24  # datagrams between two polls of the vehicle (it polls every 2 ticks)

SUPPORTED_COMMANDS = (
    M.MAV_CMD_COMPONENT_ARM_DISARM,
    M.MAV_CMD_DO_SET_MODE,
    M.MAV_CMD_NAV_TAKEOFF,
    M.MAV_CMD_NAV_LAND,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    M.MAV_CMD_DO_REPOSITION,
    M.MAV_CMD_DO_CHANGE_SPEED,
    M.MAV_CMD_SET_MESSAGE_INTERVAL,
    M.MAV_CMD_GET_MESSAGE_INTERVAL,
    M.MAV_CMD_REQUEST_MESSAGE,
    M.MAV_CMD_DO_ORBIT,
    M.MAV_CMD_MISSION_START,
    M.MAV_CMD_DO_SET_MISSION_CURRENT,
)


@pytest.fixture
def client():
    c = Client()
    yield c
    c.close()


def heartbeats_in(runner: Runner, client: Client, sim_s: float) -> int:
    client.drain()
    client.received.clear()
    runner.run_for(sim_s)
    client.drain()
    return sum(1 for m in client.received if m.get_type() == "HEARTBEAT")


@pytest.mark.parametrize(
    ("flavour", "refused"),
    [(Flavour.PX4, M.MAV_RESULT_FAILED), (Flavour.ARDUPILOT, M.MAV_RESULT_DENIED)],
)
def test_heartbeat_interval_is_refused_and_heartbeats_go_on(
    client: Client, flavour: Flavour, refused: int
) -> None:
    with make_runner(client, flavour=flavour) as runner:
        hb = M.MAVLINK_MSG_ID_HEARTBEAT
        for interval_us in (-1.0, 1e9, 2e6, 1.0):
            result = command(runner, client, M.MAV_CMD_SET_MESSAGE_INTERVAL, hb, interval_us)
            assert result == refused, interval_us
        # Back to the default is harmless and accepted.
        assert command(runner, client, M.MAV_CMD_SET_MESSAGE_INTERVAL, hb, 0) == (
            M.MAV_RESULT_ACCEPTED
        )
        # Every data stream off: the heartbeat is not a data stream.
        client.send(
            client.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 0, 0),
            runner.vehicles[0].address,
        )
        assert 4 <= heartbeats_in(runner, client, 5.0) <= 6
        types = {m.get_type() for m in client.received}
        assert "GLOBAL_POSITION_INT" not in types  # the data streams did stop
        # Non-essential streams still obey SET_MESSAGE_INTERVAL.
        gpi = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
        assert command(runner, client, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 500_000) == (
            M.MAV_RESULT_ACCEPTED
        )


def _random_message(rng: random.Random, mav) -> object:
    """A well-formed message (valid CRC) with random, often hostile, field values."""

    def f() -> float:
        return rng.choice(
            [0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e9, -1e9, rng.uniform(-1e4, 1e4)]
        )

    kind = rng.randrange(9)
    target = rng.choice([0, 1, 1, 1, 2, 255])
    if kind <= 2:
        cmd = rng.choice(SUPPORTED_COMMANDS) if rng.random() < 0.8 else rng.randrange(65536)
        p1 = float(rng.randrange(400)) if rng.random() < 0.5 else f()
        return mav.command_long_encode(target, 1, cmd, 0, p1, f(), f(), f(), f(), f(), f())
    if kind == 3:
        cmd = rng.choice(SUPPORTED_COMMANDS)
        return mav.command_int_encode(
            target, 1, rng.randrange(256), cmd, 0, 0, f(), f(), f(), f(),
            rng.randrange(-2**31, 2**31), rng.randrange(-2**31, 2**31), f(),
        )  # fmt: skip
    if kind == 4:
        return mav.set_position_target_local_ned_encode(
            0, target, 1, rng.randrange(256), rng.randrange(65536),
            f(), f(), f(), f(), f(), f(), f(), f(), f(), f(), f(),
        )  # fmt: skip
    if kind == 5:
        return mav.set_mode_encode(target, rng.randrange(256), rng.randrange(2**32))
    if kind == 6:
        return mav.request_data_stream_encode(
            target, 1, rng.randrange(256), rng.randrange(65536), rng.randrange(2)
        )
    if kind == 7:
        return rng.choice(
            [
                mav.mission_count_encode(target, 1, rng.randrange(2000), rng.randrange(256)),
                mav.mission_request_list_encode(target, 1, rng.randrange(256)),
                mav.mission_clear_all_encode(target, 1, rng.randrange(256)),
                mav.mission_set_current_encode(target, 1, rng.randrange(65536)),
                mav.mission_item_int_encode(
                    target, 1, rng.randrange(4), rng.randrange(256), rng.randrange(65536), 0, 1,
                    f(), f(), f(), f(), rng.randrange(-2**31, 2**31),
                    rng.randrange(-2**31, 2**31), f(), rng.randrange(3),
                ),
            ]
        )  # fmt: skip
    return mav.heartbeat_encode(rng.randrange(256), rng.randrange(256), 0, 0, 0, 3)


def _datagram(rng: random.Random, client: Client) -> bytes:
    r = rng.random()
    if r < 0.15:
        return rng.randbytes(rng.randrange(1, 300))
    msg = _random_message(rng, client.mav)
    data = bytearray(msg.pack(client.mav))
    client.mav.seq = (client.mav.seq + 1) & 0xFF
    if r < 0.35:  # flip a few bits or cut it short
        for _ in range(rng.randrange(1, 4)):
            i = rng.randrange(len(data))
            data[i] ^= 1 << rng.randrange(8)
        if rng.random() < 0.3:
            data = data[: rng.randrange(1, len(data))]
    elif r < 0.4:  # two messages in one datagram
        data += _random_message(rng, client.mav).pack(client.mav)
    return bytes(data)


def run_heartbeating(runner: Runner, client: Client, sim_s: float, until) -> bool:
    """Step up to ``sim_s`` while the client heartbeats at 1 Hz sim, as a ground station does."""
    v = runner.vehicles[0]
    for _ in range(math.ceil(sim_s)):
        client.send(
            client.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
            v.address,
        )
        if runner.run_for(1.0, until=until):
            return True
        client.drain()
    return until()


def fly_after(runner: Runner) -> tuple[bool, bool]:
    """(discovered, flew): a fresh client finds the vehicle and flies a take-off and a hop."""
    fresh = Client()
    try:
        v = runner.vehicles[0]
        # A fresh client knows only the vehicle's port: it says hello and waits for a heartbeat.
        fresh.send(fresh.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
                   v.address)  # fmt: skip
        discovered = wait_for(runner, fresh, "HEARTBEAT", lambda m: m.get_srcSystem() == 1, 3.0)
        if discovered is None:
            return False, False
        # Whatever the fuzz left (armed, flying, odd mode): land, then fly from the ground.
        command(runner, fresh, M.MAV_CMD_NAV_LAND)
        run_heartbeating(runner, fresh, 120.0, lambda: not v.autopilot.armed)
        run_heartbeating(runner, fresh, 1.0, lambda: False)  # touchdown reported, mode settles
        if v.autopilot.armed or v.failed:
            return True, False
        command(runner, fresh, M.MAV_CMD_DO_CHANGE_SPEED, 1, 5.0)
        if command(runner, fresh, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) != M.MAV_RESULT_ACCEPTED:
            return True, False
        home_alt = v.vehicle.home.alt_m
        nan = math.nan
        takeoff = command(runner, fresh, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan,
                          home_alt + 8.0)  # fmt: skip
        if takeoff != M.MAV_RESULT_ACCEPTED:
            return True, False
        run_heartbeating(runner, fresh, 30.0, lambda: -v.vehicle.state.down_m > 7.5)
        lat, lon, _ = v.vehicle.frame.geodetic_from_ned(10.0, 5.0, 0.0)
        hop = command(runner, fresh, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, nan, lat, lon,
                      home_alt + 8.0)  # fmt: skip

        def near() -> bool:
            s = v.vehicle.state
            return math.dist((s.north_m, s.east_m, s.down_m), (10.0, 5.0, -8.0)) < 0.5

        arrived = hop == M.MAV_RESULT_ACCEPTED and run_heartbeating(runner, fresh, 40.0, near)
        return True, bool(arrived)
    finally:
        fresh.close()


@pytest.mark.parametrize("seed", FUZZ_SEEDS)
def test_fuzzed_datagrams_leave_the_vehicle_discoverable_and_flyable(
    client: Client, seed: int
) -> None:
    rng = random.Random(seed)
    with make_runner(client, airborne_alt_m=15.0) as runner:
        v = runner.vehicles[0]
        runner.run_for(0.5)
        sent = 0
        while sent < FUZZ_DATAGRAMS:
            for _ in range(BURST):
                client.sendraw(_datagram(rng, client), v.address)
                sent += 1
            runner.step()  # any exception out of the simulator fails the test here
            runner.step()
            client.drain()
            client.received.clear()
        runner.run_for(1.0)
        c = v.counters
        print(
            f"fuzz seed {seed}: {sent} datagrams, {c.datagrams} received, {c.messages} messages, "
            f"{c.malformed} dropped as malformed, of which {c.input_errors} raised in a handler "
            f"(caught), {c.commands} commands, mode {v.mode.value}, "
            f"armed {v.autopilot.armed}, failed {v.failed}"
        )
        assert c.datagrams > 0.9 * sent  # loopback drops very few
        assert c.input_errors == 0, "a handler raised on a well-formed message"
        assert not v.failed, "the fuzz drove the physics into a fault"
        discovered, flew = fly_after(runner)
        print(f"fuzz seed {seed}: discoverable after {discovered}, flown after {flew}")
        assert discovered, "no heartbeat after the fuzz: vehicle undiscoverable"
        assert flew, "vehicle found but could not be flown after the fuzz"
