"""The runner steps a read window vehicle by vehicle (for speed); that must fly exactly as tick
by tick: the same states to the last bit and the same telemetry, datagram for datagram, with
setpoints and a mode change arriving over real UDP in between. Real JSBSim, loopback."""

from __future__ import annotations

import socket

from flight_sim.runner import POLL_EVERY_TICKS, Runner, SimConfig
from flight_sim.vehicle import CONTROL_DT_S
from tests.flight_sim.mavclient import Client, M

POS_ONLY = 0b0000_1111_1111_1000
VEHICLES = 4


def _sinks(count: int) -> tuple[list[socket.socket], int]:
    """``count`` sockets on consecutive ports (one per vehicle: --gcs-port-per-vehicle)."""
    for _ in range(50):
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind(("127.0.0.1", 0))
        base = probe.getsockname()[1]
        socks = [probe]
        try:
            for k in range(1, count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
        except OSError:
            for s in socks:
                s.close()
            continue
        for s in socks:
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        return socks, base
    raise RuntimeError("no consecutive free UDP ports")


def _drain(sock: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(sock.recv(4096))
        except BlockingIOError:
            return out


def _fly(windowed: bool) -> tuple[list[tuple[float, ...]], list[list[bytes]], float]:
    sinks, base = _sinks(VEHICLES)
    client = Client()
    config = SimConfig(
        vehicles=VEHICLES,
        speed=0.0,
        airborne_alt_m=20.0,
        bind_port=0,
        base_port=0,
        gcs_port=base,
        gcs_port_per_vehicle=True,
        offboard_timeout_s=100.0,  # two setpoints in all: no fall-back to hold
    )
    telemetry: list[list[bytes]] = [[] for _ in range(VEHICLES)]
    with Runner(config) as runner:

        def advance(seconds: float) -> None:
            ticks = round(seconds / CONTROL_DT_S)
            if windowed:
                runner.run_for(seconds)
            else:
                for _ in range(ticks):
                    runner.step()
            for k, s in enumerate(sinks):
                telemetry[k] += _drain(s)

        advance(0.5)
        for i, v in enumerate(runner.vehicles):
            client.send(
                client.mav.set_position_target_local_ned_encode(
                    0, v.system_id, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY, 15.0 + 5 * i, -8.0,
                    -25.0, 0, 0, 0, 0, 0, 0, 0, 0,
                ),
                v.address,
            )  # fmt: skip
        advance(0.25)
        for v in runner.vehicles:
            client.send(
                client.mav.command_long_encode(
                    v.system_id, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0
                ),
                v.address,
            )
        # An odd tick count: the windowed side starts and ends with single ticks.
        advance(0.25 + CONTROL_DT_S)
        for i, v in enumerate(runner.vehicles):
            client.send(
                client.mav.set_position_target_local_ned_encode(
                    0, v.system_id, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY, 30.0, 10.0 * i,
                    -20.0, 0, 0, 0, 0, 0, 0, 0, 0,
                ),
                v.address,
            )  # fmt: skip
        advance(3.0)
        states = []
        for v in runner.vehicles:
            s = v.vehicle.state
            states.append(
                (v.vehicle.lat_deg, v.vehicle.lon_deg, v.vehicle.alt_m, s.north_m, s.east_m,
                 s.down_m, s.v_north_mps, s.roll_rad, s.yaw_rate_rps, v.sim_time_s)
            )  # fmt: skip
            assert v.mode.value == "offboard"
        sim_time_s = runner.sim_time_s
    client.close()
    for s in sinks:
        s.close()
    return states, telemetry, sim_time_s


def _without_wall_clock(datagrams: list[bytes]) -> list[bytes]:
    # SYSTEM_TIME carries the wall clock; everything else is a function of the sim.
    parser = Client().parser
    kept = []
    for d in datagrams:
        msgs = parser.parse_buffer(d) or []
        assert len(msgs) == 1
        if msgs[0].get_msgId() != M.MAVLINK_MSG_ID_SYSTEM_TIME:
            kept.append(d)
    return kept


def test_windowed_stepping_flies_exactly_as_tick_by_tick() -> None:
    assert POLL_EVERY_TICKS > 1  # otherwise there is nothing to compare
    ticked_states, ticked_tm, ticked_t = _fly(windowed=False)
    windowed_states, windowed_tm, windowed_t = _fly(windowed=True)
    assert windowed_t == ticked_t
    assert windowed_states == ticked_states
    # They flew somewhere (the setpoints were followed), not just held.
    assert all(s[3] > 5.0 for s in ticked_states)
    for k in range(VEHICLES):
        a, b = _without_wall_clock(ticked_tm[k]), _without_wall_clock(windowed_tm[k])
        assert len(a) > 100
        assert a == b, f"vehicle {k + 1}: telemetry differs"
