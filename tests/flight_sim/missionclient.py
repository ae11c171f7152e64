"""Ground-station side of the mission protocol for the tests (pymavlink, lockstep)."""

from __future__ import annotations

from dataclasses import dataclass

from flight_sim.runner import Runner
from tests.flight_sim.mavclient import Client, M, wait_for


@dataclass
class Item:
    command: int
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def item_msg(client: Client, seq: int, it: Item, mission_type: int, target: int = 1):
    return client.mav.mission_item_int_encode(
        target, 1, seq, it.frame, it.command, 0, 1, *it.params,
        round(it.lat_deg * 1e7), round(it.lon_deg * 1e7), it.alt_m, mission_type,
    )  # fmt: skip


def upload(
    runner: Runner,
    client: Client,
    items: list[Item],
    mission_type: int = M.MAV_MISSION_TYPE_MISSION,
    sim_s: float = 5.0,
) -> int | None:
    """Upload as a GCS does; returns the MISSION_ACK type (None: no ACK)."""
    v = runner.vehicles[0]
    client.drain()
    client.received.clear()
    client.send(client.mav.mission_count_encode(1, 1, len(items), mission_type), v.address)
    while True:
        msg = wait_for(
            runner,
            client,
            "MISSION_REQUEST_INT",
            lambda m: m.mission_type == mission_type,
            sim_s,
        )
        ack = next(
            (
                m
                for m in client.received
                if m.get_type() == "MISSION_ACK" and m.mission_type == mission_type
            ),
            None,
        )
        if ack is not None:
            client.received.remove(ack)
            return ack.type
        if msg is None:
            return None
        client.received.remove(msg)
        client.send(item_msg(client, msg.seq, items[msg.seq], mission_type), v.address)
        if msg.seq == len(items) - 1:
            ack = wait_for(
                runner, client, "MISSION_ACK", lambda m: m.mission_type == mission_type, sim_s
            )
            if ack is not None:
                client.received.remove(ack)
            return None if ack is None else ack.type


def download(runner: Runner, client: Client, mission_type: int = M.MAV_MISSION_TYPE_MISSION):
    """Download as a GCS does; returns the MISSION_ITEM_INT messages in order."""
    v = runner.vehicles[0]
    client.drain()
    client.received.clear()
    client.send(client.mav.mission_request_list_encode(1, 1, mission_type), v.address)
    count = wait_for(runner, client, "MISSION_COUNT", lambda m: m.mission_type == mission_type)
    assert count is not None, "no MISSION_COUNT"
    out = []
    for seq in range(count.count):
        client.send(client.mav.mission_request_int_encode(1, 1, seq, mission_type), v.address)
        item = wait_for(
            runner,
            client,
            "MISSION_ITEM_INT",
            lambda m, s=seq: m.seq == s and m.mission_type == mission_type,
        )
        assert item is not None, f"no item {seq}"
        out.append(item)
    client.send(
        client.mav.mission_ack_encode(1, 1, M.MAV_MISSION_ACCEPTED, mission_type), v.address
    )
    return out
