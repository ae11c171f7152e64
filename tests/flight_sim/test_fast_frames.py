"""The direct encoders of the high-rate telemetry streams (``flight_sim.telemetry.FAST_FRAMES``)
give the very frames pymavlink packs, byte for byte, and the stream schedule sends them only
while unsigned. Real JSBSim vehicle in flight, real UDP on loopback."""

from __future__ import annotations

import math

from flight_sim.autopilot import Target
from flight_sim.runner import Runner, SimConfig
from flight_sim.telemetry import BUILDERS, FAST_FRAMES
from tests.flight_sim.mavclient import Client, M


def test_fast_frames_equal_pymavlink_frames_in_flight() -> None:
    config = SimConfig(speed=0.0, airborne_alt_m=15.0, bind_port=0, base_port=0)
    with Runner(config) as runner:
        v = runner.vehicles[0]
        v.autopilot.track(Target(north_m=30.0, east_m=-20.0, down_m=-25.0, yaw_rad=2.5))
        assert set(FAST_FRAMES) == {
            M.MAVLINK_MSG_ID_ATTITUDE,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            M.MAVLINK_MSG_ID_GPS_RAW_INT,
        }
        checked = 0
        for step in range(40):
            runner.run_for(0.1)
            for msg_id, encoder in FAST_FRAMES.items():
                v.mav_out.seq = (7 * step + msg_id) & 0xFF
                expected = BUILDERS[msg_id](v).pack(v.mav_out)
                assert encoder.frame(v) == expected, (step, msg_id)
                checked += 1
        # it flew (moving, tilted, yawing), so the fields were not all zeros
        s = v.vehicle.state
        assert math.hypot(s.north_m, s.east_m) > 5.0
    assert checked == 160


def test_zero_payload_and_extension_defaults_match() -> None:
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=9, srcComponent=1)
    att = FAST_FRAMES[M.MAVLINK_MSG_ID_ATTITUDE]
    zeros = (0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert att.encode(mav, zeros) == mav.attitude_encode(*zeros).pack(mav)  # 1-byte payload
    gps = FAST_FRAMES[M.MAVLINK_MSG_ID_GPS_RAW_INT]
    values = (123456789, 3, 473977420, 85455940, 488000, 80, 120, 250, 9000, 14)
    assert gps.encode(mav, values) == mav.gps_raw_int_encode(*values).pack(mav)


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
            runner.run_for(1.0)
            client.parser.signing.secret_key = signing_key
            msgs = client.drain()
        client.close()
        kinds = {m.get_type() for m in msgs}
        assert {"ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "GPS_RAW_INT"} <= kinds
        if signing_key is not None:
            assert all(m.get_signed() for m in msgs)
        assert abs(next(m for m in msgs if m.get_type() == "LOCAL_POSITION_NED").z + 10.0) < 1.0
