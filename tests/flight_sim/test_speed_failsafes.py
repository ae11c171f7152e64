"""Failsafe defaults follow --speed: a client that heartbeats and streams setpoints on the wall
clock (as ground stations and `uavctl run` do) keeps a vehicle at --speed 20 out of failsafe,
while explicit timeouts stay sim seconds. Paced runs on loopback, a few wall seconds each."""

from __future__ import annotations

import threading
import time

from flight_sim.flavours import Flavour
from flight_sim.modes import Mode
from flight_sim.runner import Runner, SimConfig, failsafe_timeouts_s
from tests.flight_sim.mavclient import Client, M

POS_ONLY = 0b0000_1111_1111_1000


def test_default_timeouts_are_wall_seconds_times_speed() -> None:
    assert failsafe_timeouts_s(SimConfig(speed=20.0)) == (100.0, 20.0)
    assert failsafe_timeouts_s(SimConfig(speed=1.0)) == (5.0, 1.0)
    assert failsafe_timeouts_s(SimConfig(speed=0.0)) == (5.0, 1.0)  # unpaced: sim seconds
    explicit = SimConfig(speed=20.0, gcs_timeout_s=7.0, offboard_timeout_s=0.5)
    assert failsafe_timeouts_s(explicit) == (7.0, 0.5)


def test_wall_clock_client_stays_out_of_failsafe_at_speed_20() -> None:
    client = Client()
    config = SimConfig(
        speed=20.0, base_port=client.port, bind_port=0, airborne_alt_m=10.0, flavour=Flavour.PX4
    )
    runner = Runner(config)
    stop = threading.Event()
    thread = threading.Thread(target=runner.run, kwargs={"stop": stop}, daemon=True)
    thread.start()
    v = runner.vehicles[0]
    try:

        def setpoint() -> None:
            client.send(
                client.mav.set_position_target_local_ned_encode(
                    0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY, 5.0, 0, -10.0, 0, 0, 0, 0, 0, 0,
                    0, 0,
                ),
                v.address,
            )  # fmt: skip

        setpoint()
        time.sleep(0.05)
        client.send(
            client.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0),
            v.address,
        )
        # 1 Hz heartbeats and 10 Hz setpoints, wall clock, for 4 wall s = 80 sim s.
        t0 = time.monotonic()
        next_hb = t0
        modes = set()
        while time.monotonic() - t0 < 4.0:
            now = time.monotonic()
            if now >= next_hb:
                client.send(
                    client.mav.heartbeat_encode(
                        M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
                    ),
                    v.address,
                )
                next_hb += 1.0
            setpoint()
            client.drain()
            client.received.clear()
            if runner.sim_time_s > 5.0:
                modes.add(v.mode)
            time.sleep(0.1)
        assert runner.sim_time_s > 60.0  # it did run at speed ~20
        assert modes == {Mode.OFFBOARD}
        assert not v.failsafes.gcs_lost
    finally:
        stop.set()
        thread.join(10.0)
        runner.close()
        client.close()
