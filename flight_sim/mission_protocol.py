"""The MAVLink mission protocol on the vehicle side: upload, download, clear and set-current for
the three plan types (mission, fence, rally), stored separately.

Upload is atomic: a new plan replaces the old one only once every item arrived and validated
(then MISSION_ACK ACCEPTED); an error or a cancelled transfer leaves the stored plan as it was.
The vehicle drives upload retries as mavlink.io specifies: it re-requests a missing item every
``ITEM_TIMEOUT_S`` (250 ms) and gives up after ``MAX_RETRIES`` (5) unanswered requests
(MISSION_ACK OPERATION_CANCELLED). Out-of-sequence items are dropped and the expected one
re-requested. Download is driven by the ground station; the vehicle answers MISSION_REQUEST_INT
(and the deprecated MISSION_REQUEST) with MISSION_ITEM_INT. Protocol timeouts are wall seconds:
they are about the link to a ground station, which runs on the wall clock whatever ``--speed``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

if TYPE_CHECKING:
    from flight_sim.mavlink_endpoint import MavlinkVehicle

M = mavutil.mavlink

ITEM_TIMEOUT_S = 0.25
MAX_RETRIES = 5
MAX_ITEMS = 1000
TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)
GLOBAL_INT_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
GLOBAL_FLOAT_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT})


@dataclass(slots=True)
class PlanItem:
    """One stored item, as MISSION_ITEM_INT carries it (lat/lon in 1e-7 degrees)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7


@dataclass
class _Upload:
    mission_type: int
    count: int
    peer: tuple[int, int]
    items: list[PlanItem]
    requested_at_s: float
    retries: int = 0


Validator = Callable[[int, list[PlanItem]], int]


class MissionStore:
    """The plans of one vehicle and the transfer in progress (at most one upload at a time)."""

    def __init__(self, ep: MavlinkVehicle, validate: Validator, on_stored: Callable[[int], None]):
        self._ep = ep
        self._validate = validate
        self._on_stored = on_stored
        self.plans: dict[int, list[PlanItem]] = {t: [] for t in TYPES}
        self._upload: _Upload | None = None
        self.clock: Callable[[], float] = time.monotonic
        self.uploads_accepted = 0
        self.uploads_failed = 0

    @property
    def mission(self) -> list[PlanItem]:
        return self.plans[M.MAV_MISSION_TYPE_MISSION]

    # --- messages out --------------------------------------------------------------------------
    def _ack(self, peer: tuple[int, int], result: int, mission_type: int) -> None:
        ep = self._ep
        ep.send(ep.mav_out.mission_ack_encode(peer[0], peer[1], result, mission_type))

    def _request(self, up: _Upload) -> None:
        ep = self._ep
        seq = len(up.items)
        up.requested_at_s = self.clock()
        ep.send(ep.mav_out.mission_request_int_encode(up.peer[0], up.peer[1], seq, up.mission_type))

    def mission_current_fields(self) -> tuple[int, int, int, int]:
        """MISSION_CURRENT's values, in the order of ``mission_current_encode``."""
        nav = self._ep.navigator
        total = len(self.mission)
        return nav.current_seq if total else 0, total, nav.mission_state(), nav.in_mission_mode()

    def mission_current(self) -> mavlink2.MAVLink_message:
        return self._ep.mav_out.mission_current_encode(*self.mission_current_fields())

    # --- messages in ---------------------------------------------------------------------------
    def handle_count(self, msg: mavlink2.MAVLink_message) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type not in TYPES:
            self._ack(peer, M.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if msg.count > MAX_ITEMS:
            self._ack(peer, M.MAV_MISSION_NO_SPACE, mission_type)
            return
        if msg.count == 0:
            self._store(mission_type, [])
            self._ack(peer, M.MAV_MISSION_ACCEPTED, mission_type)
            return
        # A new MISSION_COUNT restarts any transfer in progress (the ground station gave up).
        self._upload = _Upload(mission_type, msg.count, peer, [], 0.0)
        self._request(self._upload)

    def handle_item(self, msg: mavlink2.MAVLink_message) -> None:
        up = self._upload
        mission_type = getattr(msg, "mission_type", 0)
        if up is None or mission_type != up.mission_type:
            return
        if msg.seq != len(up.items):
            self._request(up)  # out of sequence: drop it, ask again for the expected one
            return
        if msg.get_type() == "MISSION_ITEM" and msg.frame in GLOBAL_FLOAT_FRAMES:
            x, y = round(msg.x * 1e7), round(msg.y * 1e7)
            frame = (
                M.MAV_FRAME_GLOBAL_INT
                if msg.frame == M.MAV_FRAME_GLOBAL
                else M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            )
        else:
            x, y, frame = int(msg.x), int(msg.y), msg.frame
        up.items.append(
            PlanItem(
                msg.seq, frame, msg.command, msg.current, msg.autocontinue,
                msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z, mission_type,
            )
        )  # fmt: skip
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up)
            return
        self._upload = None
        result = self._validate(mission_type, up.items)
        if result == M.MAV_MISSION_ACCEPTED:
            self._store(mission_type, up.items)
            self.uploads_accepted += 1
        else:
            self.uploads_failed += 1
        self._ack(up.peer, result, mission_type)

    def handle_request_list(self, msg: mavlink2.MAVLink_message) -> None:
        ep = self._ep
        mission_type = getattr(msg, "mission_type", 0)
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if mission_type not in TYPES:
            self._ack(peer, M.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        count = len(self.plans[mission_type])
        ep.send(ep.mav_out.mission_count_encode(peer[0], peer[1], count, mission_type))

    def handle_request(self, msg: mavlink2.MAVLink_message) -> None:
        ep = self._ep
        mission_type = getattr(msg, "mission_type", 0)
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        plan = self.plans.get(mission_type)
        if plan is None or not 0 <= msg.seq < len(plan):
            self._ack(peer, M.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        it = plan[msg.seq]
        is_mission = mission_type == M.MAV_MISSION_TYPE_MISSION
        current = int(is_mission and it.seq == ep.navigator.current_seq)
        ep.send(
            ep.mav_out.mission_item_int_encode(
                peer[0], peer[1], it.seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type,
            )
        )  # fmt: skip

    def handle_ack(self, msg: mavlink2.MAVLink_message) -> None:
        """A ground station's ACK ends a download (nothing to do) or cancels our upload."""
        up = self._upload
        same_type = up is not None and getattr(msg, "mission_type", 0) == up.mission_type
        if same_type and msg.type != M.MAV_MISSION_ACCEPTED:
            self._upload = None
            self.uploads_failed += 1

    def handle_clear_all(self, msg: mavlink2.MAVLink_message) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type == M.MAV_MISSION_TYPE_ALL:
            for t in TYPES:
                self._store(t, [])
        elif mission_type in TYPES:
            self._store(mission_type, [])
        else:
            self._ack(peer, M.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        self._upload = None
        self._ack(peer, M.MAV_MISSION_ACCEPTED, mission_type)

    def handle_set_current(self, msg: mavlink2.MAVLink_message) -> None:
        ep = self._ep
        if ep.navigator.set_current(msg.seq):
            ep.streams.send_message(M.MAVLINK_MSG_ID_MISSION_CURRENT)
        else:
            ep.statustext(M.MAV_SEVERITY_WARNING, f"mission: no item {msg.seq}")

    # --- time ----------------------------------------------------------------------------------
    def poll_timeouts(self) -> None:
        """Re-request an item that did not come; give up after MAX_RETRIES."""
        up = self._upload
        if up is None or self.clock() - up.requested_at_s < ITEM_TIMEOUT_S:
            return
        if up.retries >= MAX_RETRIES:
            self._upload = None
            self.uploads_failed += 1
            self._ack(up.peer, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            self._ep.statustext(M.MAV_SEVERITY_WARNING, "mission upload timed out")
            return
        up.retries += 1
        self._request(up)

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    def _store(self, mission_type: int, items: list[PlanItem]) -> None:
        self.plans[mission_type] = list(items)
        self._on_stored(mission_type)
