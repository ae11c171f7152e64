"""A minimal MAVLink ground-side client for the protocol tests: real UDP on loopback, pymavlink
encoding, and helpers that step the simulator in sim time while waiting (lockstep)."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from flight_sim.runner import Runner, SimConfig

M = mavutil.mavlink
CLIENT_SYSID = 255
CLIENT_COMPID = M.MAV_COMP_ID_MISSIONPLANNER


class Client:
    def __init__(self, key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink2.MAVLink(None, srcSystem=CLIENT_SYSID, srcComponent=CLIENT_COMPID)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        self.received: list[mavlink2.MAVLink_message] = []

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: mavlink2.MAVLink_message, dest: tuple[str, int]) -> None:
        self.sendraw(msg.pack(self.mav), dest)
        self.mav.seq = (self.mav.seq + 1) & 0xFF

    def sendraw(self, data: bytes, dest: tuple[str, int]) -> None:
        self.sock.sendto(data, dest)

    def drain(self) -> list[mavlink2.MAVLink_message]:
        out = []
        while True:
            try:
                data, _ = self.sock.recvfrom(4096)
            except BlockingIOError:
                break
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() != "BAD_DATA":
                    out.append(msg)
        self.received += out
        return out


def make_runner(client: Client, **overrides) -> Runner:
    config = SimConfig(base_port=client.port, bind_port=0, speed=0.0, **overrides)
    return Runner(config)


def wait_for(
    runner: Runner,
    client: Client,
    msg_type: str,
    cond: Callable[[mavlink2.MAVLink_message], bool] = lambda m: True,
    sim_s: float = 5.0,
) -> mavlink2.MAVLink_message | None:
    """Step the sim in 1/60 s chunks until a matching message arrives (None after sim_s)."""
    ticks = 0
    while ticks * (1 / 120) < sim_s:
        for msg in client.drain():
            if msg.get_type() == msg_type and cond(msg):
                return msg
        runner.step()
        runner.step()
        ticks += 2
    for msg in client.drain():
        if msg.get_type() == msg_type and cond(msg):
            return msg
    return None


def command(
    runner: Runner,
    client: Client,
    cmd: int,
    *params: float,
    target_system: int = 1,
    sim_s: float = 2.0,
) -> int | None:
    """COMMAND_LONG and wait for its COMMAND_ACK; returns the result (None: no ACK)."""
    p = list(params) + [0.0] * (7 - len(params))
    vehicle = runner.vehicles[target_system - 1]
    client.send(client.mav.command_long_encode(target_system, 1, cmd, 0, *p), vehicle.address)
    ack = wait_for(runner, client, "COMMAND_ACK", lambda m: m.command == cmd, sim_s)
    return None if ack is None else ack.result


def seen(
    client: Client,
    msg_type: str,
    cond: Callable[[mavlink2.MAVLink_message], bool] = lambda m: True,
) -> mavlink2.MAVLink_message | None:
    """The latest matching message received so far (drains the socket first)."""
    client.drain()
    for msg in reversed(client.received):
        if msg.get_type() == msg_type and cond(msg):
            return msg
    return None
