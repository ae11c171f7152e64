"""The direct encoders of the telemetry messages (``flight_sim.telemetry.FAST_FRAMES``) give the
very frames pymavlink packs, byte for byte, and the stream schedule sends them only while
unsigned. Real JSBSim vehicles in flight, real UDP on loopback."""

from __future__ import annotations

import math
import random
import socket
import types

import pytest
from pymavlink.dialects.v20 import common as mavlink2

import flight_sim.link
from flight_sim import telemetry
from flight_sim.autopilot import Target
from flight_sim.runner import Runner, SimConfig
from flight_sim.streams import Streams
from flight_sim.telemetry import BUILDERS, FAST_FRAMES, MESSAGES
from tests.flight_sim.mavclient import Client, M

# integer field types: (bits, signed)
INT_TYPES = {
    "char": (8, False),
    "uint8_t": (8, False),
    "int8_t": (8, True),
    "uint16_t": (16, False),
    "int16_t": (16, True),
    "uint32_t": (32, False),
    "int32_t": (32, True),
    "uint64_t": (64, False),
    "int64_t": (64, True),
}


def test_crc_equals_pymavlink_pure_python_x25crc() -> None:
    rng = random.Random(13)
    for n in [*range(64), 255, 280, 1000]:
        data = bytes(rng.randrange(256) for _ in range(n))
        expected = mavlink2._x25crc_slow(data).crc  # pymavlink's own, without fastcrc
        assert telemetry.crc16_mcrf4xx_hqx(data) == expected, n
        assert telemetry.crc16_mcrf4xx(data) == expected, n
    assert telemetry.BIT_REVERSED[0b0000_0001] == 0b1000_0000
    assert telemetry.BIT_REVERSED[0b1100_1010] == 0b0101_0011


def test_every_streamed_message_has_a_fast_frame() -> None:
    from flight_sim.streams import DEFAULT_INTERVALS_S, ON_REQUEST

    assert set(DEFAULT_INTERVALS_S) | ON_REQUEST <= set(FAST_FRAMES)
    assert set(FAST_FRAMES) == set(BUILDERS) == set(MESSAGES)


def test_fast_frames_equal_pymavlink_frames_in_flight() -> None:
    config = SimConfig(speed=0.0, airborne_alt_m=15.0, bind_port=0, base_port=0)
    with Runner(config) as runner:
        v = runner.vehicles[0]
        target = Target(north_m=30.0, east_m=-20.0, down_m=-25.0, yaw_rad=2.5, v_east_mps=-0.5)
        v.autopilot.track(target)
        # as if an OFFBOARD controller streamed it: POSITION_TARGET_LOCAL_NED reports it
        v.setpoints.followed = lambda: target  # type: ignore[method-assign]
        checked = dict.fromkeys(MESSAGES, 0)
        for step in range(40):
            runner.run_for(0.1)
            for msg_id, (cls, fields) in MESSAGES.items():
                values = fields(v)
                assert values is not None, cls.msgname
                for seq in ((7 * step + msg_id) & 0xFF, 255, 0):
                    v.mav_out.seq = seq
                    expected = cls(*values).pack(v.mav_out)
                    assert FAST_FRAMES[msg_id].encode(v.mav_out, values) == expected
                    assert FAST_FRAMES[msg_id].frame(v)[:6] == expected[:6]  # header at seq
                checked[msg_id] += 1
        # the builders are the same fields in pymavlink's message object
        for msg_id, builder in BUILDERS.items():
            if msg_id != M.MAVLINK_MSG_ID_SYSTEM_TIME:  # wall-clock time in it
                values = MESSAGES[msg_id][1](v)
                assert builder(v).pack(v.mav_out) == MESSAGES[msg_id][0](*values).pack(v.mav_out)
        # it flew (moving, tilted, yawing), so the fields were not all zeros
        s = v.vehicle.state
        assert math.hypot(s.north_m, s.east_m) > 5.0
    assert set(checked.values()) == {40}


def _edge_values(cls: type[mavlink2.MAVLink_message], kind: str, rng: random.Random) -> list:
    """Values for every field of ``cls`` in encode order: ``kind`` min / max / zero / float
    specials / random; arrays get the same per element."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    out = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if ftype in ("float", "double"):
            choice = {
                "min": -3.4e38,
                "max": 3.4e38,
                "zero": 0.0,
                "special": rng.choice([math.nan, math.inf, -math.inf, -0.0, 1e-45]),
            }
            value = choice.get(kind, rng.uniform(-1e6, 1e6))
        else:
            bits, signed = INT_TYPES[ftype]
            lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
            value = {
                "min": lo,
                "max": hi,
                "zero": 0,
                "special": rng.choice([lo, lo + 1, 1, hi]),
            }.get(kind, rng.randint(lo, hi))
        n = lengths[name]
        out.append([value] * n if n else value)
    return out


@pytest.mark.parametrize("msg_id", sorted(MESSAGES))
def test_fast_frames_equal_pymavlink_frames_at_edge_values(msg_id: int) -> None:
    cls = MESSAGES[msg_id][0]
    rng = random.Random(msg_id)
    mavs = [mavlink2.MAVLink(None, srcSystem=s, srcComponent=c) for s, c in ((1, 1), (255, 0))]
    signer = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    signer.signing.secret_key = bytes(range(100, 132))
    signer.signing.link_id = 7
    signer.signing.sign_outgoing = True
    mavs.append(signer)
    cases = [_edge_values(cls, k, rng) for k in ("min", "max", "zero", "special", "special")]
    cases += [_edge_values(cls, "random", rng) for _ in range(20)]
    # trailing zeros cut: only the first wire field set, then only the last one
    first = cls.fieldnames.index(cls.ordered_fieldnames[0])
    last = cls.fieldnames.index(cls.ordered_fieldnames[-1])
    for keep in (first, last):
        values = _edge_values(cls, "zero", rng)
        values[keep] = _edge_values(cls, "max", rng)[keep]
        cases.append(values)
    fast = FAST_FRAMES[msg_id]
    for k, values in enumerate(cases):
        # the signing timestamp: pymavlink's start, then near the 48-bit wrap, then past it
        signer.signing.timestamp = (0x1234_5678_9A, (1 << 48) - 1, 1 << 48)[k % 3]
        for mav in mavs:
            mav.seq = (k * 37) & 0xFF if k % 3 else 255
            stamp = mav.signing.timestamp
            expected = cls(*values).pack(mav)
            stamp_after = mav.signing.timestamp
            mav.signing.timestamp = stamp
            assert fast.encode(mav, values) == expected, (cls.msgname, values)
            assert mav.signing.timestamp == stamp_after
    assert len(expected) == len(fast.encode(mavs[0], values)) + 13  # signed: 13 bytes more
    zero_frame = fast.encode(mavs[0], _edge_values(cls, "zero", rng))
    assert zero_frame[1] == 1  # an all-zero payload keeps one byte, as pymavlink's


def test_zero_payload_and_extension_defaults_match() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=9, srcComponent=1)
    att = FAST_FRAMES[M.MAVLINK_MSG_ID_ATTITUDE]
    zeros = (0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert att.encode(mav, zeros) == mav.attitude_encode(*zeros).pack(mav)  # 1-byte payload
    gps = FAST_FRAMES[M.MAVLINK_MSG_ID_GPS_RAW_INT]
    values = (123456789, 3, 473977420, 85455940, 488000, 80, 120, 250, 9000, 14)
    # fewer values than fields: the extension fields default to 0, as in gps_raw_int_encode
    assert gps.encode(mav, values) == mav.gps_raw_int_encode(*values).pack(mav)
    assert gps.encode(mav, (*values, 0, 0, 0, 0, 0, 5)) != gps.encode(mav, values)


def _flight_datagrams(
    packed: bool, monkeypatch: pytest.MonkeyPatch, signing_key: bytes | None = None
) -> list[bytes]:
    """Every datagram two vehicles send in 6 sim s of flight, with a POSITION_TARGET stream
    asked for and an ATTITUDE rate change half way; ``packed``: through pymavlink's messages.
    The wall clock (SYSTEM_TIME, the first signing timestamp) is held still."""
    with monkeypatch.context() as patch:
        clock = types.SimpleNamespace(time=lambda: 1.75e9)
        patch.setattr(telemetry, "time", clock)
        patch.setattr(flight_sim.link, "time", clock)
        if packed:
            patch.setattr(Streams, "send_due", Streams._send_due_packed)
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        sink.bind(("127.0.0.1", 0))
        sink.setblocking(False)
        config = SimConfig(
            vehicles=2,
            speed=0.0,
            airborne_alt_m=20.0,
            bind_port=0,
            gcs_port=sink.getsockname()[1],
            base_port=0,
            signing_key=signing_key,
        )
        out: list[bytes] = []
        with Runner(config) as runner:
            for i, v in enumerate(runner.vehicles):
                target = Target(north_m=20.0 + i, east_m=-10.0, down_m=-25.0)
                v.autopilot.track(target)
                v.setpoints.followed = lambda t=target: t  # type: ignore[method-assign]
                v.streams.set_interval(M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 50_000)
            for k in range(60):
                runner.run_for(0.1)
                if k == 30:
                    runner.vehicles[1].streams.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, 30_000)
                    runner.vehicles[0].streams.set_interval(M.MAVLINK_MSG_ID_HOME_POSITION, -1)
                while True:
                    try:
                        out.append(sink.recv(4096))
                    except BlockingIOError:
                        break
        sink.close()
    return out


@pytest.mark.parametrize("signing_key", [None, bytes(range(32))], ids=["unsigned", "signed"])
def test_streams_put_the_same_bytes_on_the_wire_as_pymavlink(
    monkeypatch: pytest.MonkeyPatch, signing_key: bytes | None
) -> None:
    fast = _flight_datagrams(False, monkeypatch, signing_key)
    packed = _flight_datagrams(True, monkeypatch, signing_key)
    assert len(fast) == len(packed) > 2 * 256  # each link's sequence number wrapped
    assert fast == packed
    # one frame per datagram, each link's sequence numbers consecutive modulo 256, signed
    # frames with a valid signature and timestamps one apart
    parser = mavlink2.MAVLink(None)
    parser.signing.secret_key = signing_key
    last_stamp: dict[int, int] = {}
    last_seq: dict[int, int] = {}
    kinds = set()
    for data in fast:
        (msg,) = parser.parse_buffer(data)
        kinds.add(msg.get_type())
        assert msg.get_type() != "BAD_DATA", msg
        sysid, seq = msg.get_srcSystem(), msg.get_seq()
        if sysid in last_seq:
            assert seq == (last_seq[sysid] + 1) & 0xFF
        last_seq[sysid] = seq
        assert msg.get_signed() == (signing_key is not None)
        if signing_key is not None:
            stamp = int.from_bytes(data[-12:-6], "little")
            assert stamp == last_stamp.get(sysid, stamp - 1) + 1
            last_stamp[sysid] = stamp
    assert {"POSITION_TARGET_LOCAL_NED", "HOME_POSITION", "SYSTEM_TIME", "HEARTBEAT"} <= kinds


def test_telemetry_parses_the_same_and_signed_streams_stay_signed() -> None:
    key = bytes(range(32))
    for signing_key in (None, key):
        client = Client(key=signing_key)
        config = SimConfig(
            speed=0.0, airborne_alt_m=10.0, bind_port=0, base_port=client.port, signing_key=key
        ) if signing_key else SimConfig(
            speed=0.0, airborne_alt_m=10.0, bind_port=0, base_port=client.port
        )  # fmt: skip
        with Runner(config) as runner:
            runner.run_for(3.0)
            client.parser.signing.secret_key = signing_key
            msgs = client.drain()
        client.close()
        kinds = {m.get_type() for m in msgs}
        assert {
            "ATTITUDE",
            "GLOBAL_POSITION_INT",
            "LOCAL_POSITION_NED",
            "GPS_RAW_INT",
            "HEARTBEAT",
            "SYS_STATUS",
            "EXTENDED_SYS_STATE",
            "HOME_POSITION",
            "SYSTEM_TIME",
            "MISSION_CURRENT",
        } <= kinds
        if signing_key is not None:
            assert all(m.get_signed() for m in msgs)
        else:
            assert not any(m.get_signed() for m in msgs)
        assert abs(next(m for m in msgs if m.get_type() == "LOCAL_POSITION_NED").z + 10.0) < 1.0
