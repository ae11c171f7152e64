"""Controller side of the MAVLink mission protocol: upload, download and clear plans (mission,
fence, rally), and the geofence a run gives each vehicle.

Transfers follow mavlink.io's mission protocol as a ground station: MISSION_COUNT, then one
MISSION_ITEM_INT per MISSION_REQUEST_INT (or deprecated MISSION_REQUEST) until MISSION_ACK; a
request or ACK that does not come within ``timeout_s`` (default 1.5 s, the protocol's default) is
retried up to ``retries`` times (default 5). Download is MISSION_REQUEST_LIST, MISSION_COUNT,
then MISSION_REQUEST_INT per item (items re-requested the same way) and a final MISSION_ACK.

``install_area_fence`` uploads the scenario's area (plus a margin) as one inclusion polygon and
its altitude band as the flavour's fence altitude parameters (PX4 GF_MAX_VER_DIST; ArduPilot
FENCE_ALT_MAX / FENCE_ALT_MIN), then reads both back and compares: the autopilot then protects the
area too (the controller's own clamp stays).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavctl.mavlink.commands import set_parameter
from uavctl.mavlink.connection import LinkError, VehicleLink
from uavctl.mavlink.frames import ScenarioFrame
from uavctl.mavlink.safety import AreaBox
from uavctl.mavlink.telemetry import Flavour

MISSION = mavlink2.MAV_MISSION_TYPE_MISSION
FENCE = mavlink2.MAV_MISSION_TYPE_FENCE
RALLY = mavlink2.MAV_MISSION_TYPE_RALLY
DEFAULT_TIMEOUT_S = 1.5
DEFAULT_RETRIES = 5
# The fence sits this far outside the area the controller clamps its setpoints into, so tracking
# overshoot near an edge does not trip the autopilot's fence action.
FENCE_MARGIN_M = 25.0
FENCE_ALT_MARGIN_M = 10.0
# Fence altitude parameters per flavour: (maximum, minimum or None), metres above home.
FENCE_ALT_PARAMS: dict[Flavour, tuple[str, str | None]] = {
    Flavour.PX4: ("GF_MAX_VER_DIST", None),
    Flavour.ARDUPILOT: ("FENCE_ALT_MAX", "FENCE_ALT_MIN"),
}
_DEG_E7_TOLERANCE = 1  # 1e-7 degree rounding


class MissionTransferError(LinkError):
    """A plan transfer failed: refused (``result`` names the MAV_MISSION_RESULT) or timed out."""

    def __init__(self, message: str, result: int | None = None) -> None:
        super().__init__(message)
        self.result = result

    @property
    def result_name(self) -> str | None:
        if self.result is None:
            return None
        entry = mavlink2.enums["MAV_MISSION_RESULT"].get(self.result)
        return entry.name if entry is not None else str(self.result)


@dataclass(frozen=True)
class PlanItem:
    """One mission item as MISSION_ITEM_INT carries it (lat/lon in degrees here)."""

    command: int
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    frame: int = mavlink2.MAV_FRAME_GLOBAL_INT
    autocontinue: int = 1

    def encode(self, link: VehicleLink, seq: int, mission_type: int) -> object:
        return link.mav.mission_item_int_encode(
            _system_id(link), mavlink2.MAV_COMP_ID_AUTOPILOT1, seq, self.frame, self.command,
            0, self.autocontinue, *self.params, round(self.lat_deg * 1e7),
            round(self.lon_deg * 1e7), self.alt_m, mission_type,
        )  # fmt: skip


def _system_id(link: VehicleLink) -> int:
    if link.system_id is None:
        raise LinkError(f"vehicle at {link.url}: system id unknown (wait_heartbeat() first)")
    return link.system_id


def _kind(mission_type: int) -> str:
    return {MISSION: "mission", FENCE: "fence", RALLY: "rally"}.get(mission_type, "plan")


def _wait_new(
    link: VehicleLink, counts: dict[str, int], types: tuple[str, ...], timeout_s: float
) -> object | None:
    """The first message of ``types`` newer than ``counts`` within ``timeout_s`` (else None)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for t in types:
            if link.message_count(t) > counts.get(t, 0):
                counts[t] = link.message_count(t)
                return link.latest_message(t)
        time.sleep(0.005)
    return None


def upload_plan(
    link: VehicleLink,
    items: list[PlanItem],
    mission_type: int = MISSION,
    *,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
) -> None:
    """Upload ``items`` as the vehicle's plan of ``mission_type``; raises MissionTransferError."""
    sid, comp = _system_id(link), mavlink2.MAV_COMP_ID_AUTOPILOT1
    kinds = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
    counts = {t: link.message_count(t) for t in kinds}
    count_msg = link.mav.mission_count_encode(sid, comp, len(items), mission_type)
    link.send(count_msg)
    last_sent = count_msg
    misses = 0
    while True:
        msg = _wait_new(link, counts, kinds, timeout_s)
        if msg is None:
            misses += 1
            if misses > retries:
                raise MissionTransferError(
                    f"vehicle {link.name}: {_kind(mission_type)} upload timed out "
                    f"({retries} retries of {timeout_s:g} s)"
                )
            link.send(last_sent)  # the vehicle missed it, or we missed its answer
            continue
        if getattr(msg, "mission_type", MISSION) != mission_type:
            continue
        if msg.get_type() == "MISSION_ACK":
            if msg.type == mavlink2.MAV_MISSION_ACCEPTED:
                return
            error = MissionTransferError("", msg.type)
            raise MissionTransferError(
                f"vehicle {link.name} refused the {_kind(mission_type)}: {error.result_name}",
                msg.type,
            )
        misses = 0
        if not 0 <= msg.seq < len(items):
            raise MissionTransferError(
                f"vehicle {link.name} asked for item {msg.seq} of {len(items)}"
            )
        last_sent = items[msg.seq].encode(link, msg.seq, mission_type)
        link.send(last_sent)


def download_plan(
    link: VehicleLink,
    mission_type: int = MISSION,
    *,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
) -> list[PlanItem]:
    """The vehicle's plan of ``mission_type``; raises MissionTransferError."""
    sid, comp = _system_id(link), mavlink2.MAV_COMP_ID_AUTOPILOT1

    def ask(request: object, reply: str, ok) -> object:
        counts = {
            reply: link.message_count(reply),
            "MISSION_ACK": link.message_count("MISSION_ACK"),
        }
        for _ in range(retries + 1):
            link.send(request)
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                msg = _wait_new(link, counts, (reply, "MISSION_ACK"), deadline - time.monotonic())
                if msg is None:
                    break
                if getattr(msg, "mission_type", MISSION) != mission_type:
                    continue
                if msg.get_type() == "MISSION_ACK":
                    raise MissionTransferError(
                        f"vehicle {link.name}: {_kind(mission_type)} download refused",
                        msg.type,
                    )
                if ok(msg):
                    return msg
        raise MissionTransferError(
            f"vehicle {link.name}: no {reply} for the {_kind(mission_type)} download"
        )

    count = ask(
        link.mav.mission_request_list_encode(sid, comp, mission_type),
        "MISSION_COUNT",
        lambda m: True,
    ).count
    items = []
    for seq in range(count):
        m = ask(
            link.mav.mission_request_int_encode(sid, comp, seq, mission_type),
            "MISSION_ITEM_INT",
            lambda m, s=seq: m.seq == s,
        )
        items.append(
            PlanItem(m.command, m.x * 1e-7, m.y * 1e-7, m.z,
                     (m.param1, m.param2, m.param3, m.param4), m.frame, m.autocontinue)
        )  # fmt: skip
    link.send(link.mav.mission_ack_encode(sid, comp, mavlink2.MAV_MISSION_ACCEPTED, mission_type))
    return items


def clear_plan(link: VehicleLink, mission_type: int = MISSION, *, timeout_s: float = 1.5) -> None:
    sid, comp = _system_id(link), mavlink2.MAV_COMP_ID_AUTOPILOT1
    counts = {"MISSION_ACK": link.message_count("MISSION_ACK")}
    for _ in range(DEFAULT_RETRIES + 1):
        link.send(link.mav.mission_clear_all_encode(sid, comp, mission_type))
        msg = _wait_new(link, counts, ("MISSION_ACK",), timeout_s)
        if msg is not None and msg.type == mavlink2.MAV_MISSION_ACCEPTED:
            return
        if msg is not None:
            raise MissionTransferError(f"vehicle {link.name} refused the clear", msg.type)
    raise MissionTransferError(f"vehicle {link.name}: no MISSION_ACK for MISSION_CLEAR_ALL")


# --- the run's geofence -----------------------------------------------------------------------


@dataclass
class FenceReport:
    """What one vehicle holds after ``install_area_fence`` (``ok``: polygon and limits as sent)."""

    vehicle: str
    ok: bool
    vertices: list[tuple[float, float]] = field(default_factory=list)
    alt_max_m: float | None = None
    alt_min_m: float | None = None
    error: str | None = None

    def as_event(self) -> dict[str, object]:
        return {
            "name": self.vehicle,
            "ok": self.ok,
            "vertices_deg": [list(v) for v in self.vertices],
            "alt_max_above_home_m": self.alt_max_m,
            "alt_min_above_home_m": self.alt_min_m,
            "error": self.error,
        }


def area_fence(
    frame: ScenarioFrame, area: AreaBox, margin_m: float = FENCE_MARGIN_M
) -> list[PlanItem]:
    """One inclusion polygon around ``area`` (scenario x/y) grown by ``margin_m``."""
    corners = [
        (area.x_min_m - margin_m, area.y_min_m - margin_m),
        (area.x_max_m + margin_m, area.y_min_m - margin_m),
        (area.x_max_m + margin_m, area.y_max_m + margin_m),
        (area.x_min_m - margin_m, area.y_max_m + margin_m),
    ]
    vertex = mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    items = []
    for x, y in corners:
        lat, lon, _ = frame.xy_to_geodetic(x, y, 0.0)
        items.append(PlanItem(vertex, lat, lon, 0.0, (float(len(corners)), 0.0, 0.0, 0.0)))
    return items


def install_area_fence(
    link: VehicleLink,
    frame: ScenarioFrame,
    area: AreaBox,
    band_above_home_m: tuple[float, float],
    flavour: Flavour,
    *,
    margin_m: float = FENCE_MARGIN_M,
    alt_margin_m: float = FENCE_ALT_MARGIN_M,
) -> FenceReport:
    """Upload the area polygon and the altitude band (above this vehicle's home), read both back.

    Never raises for a vehicle that refuses: the report says what went wrong."""
    items = area_fence(frame, area, margin_m)
    report = FenceReport(link.name, ok=False)
    try:
        upload_plan(link, items, FENCE)
        back = download_plan(link, FENCE)
        report.vertices = [(it.lat_deg, it.lon_deg) for it in back]
        same = len(back) == len(items) and all(
            b.command == it.command
            and abs(round(b.lat_deg * 1e7) - round(it.lat_deg * 1e7)) <= _DEG_E7_TOLERANCE
            and abs(round(b.lon_deg * 1e7) - round(it.lon_deg * 1e7)) <= _DEG_E7_TOLERANCE
            for b, it in zip(back, items, strict=True)
        )
        if not same:
            report.error = f"read back {len(back)} items that differ from the {len(items)} sent"
            return report
        max_name, min_name = FENCE_ALT_PARAMS[flavour]
        low_m, high_m = band_above_home_m
        wanted_max = high_m + alt_margin_m
        report.alt_max_m = set_parameter(link, max_name, wanted_max)
        if abs(report.alt_max_m - wanted_max) > 1e-3:
            report.error = f"{max_name} stays {report.alt_max_m:g} (sent {wanted_max:g})"
            return report
        if min_name is not None and low_m - alt_margin_m > 0.0:
            wanted_min = low_m - alt_margin_m
            report.alt_min_m = set_parameter(link, min_name, wanted_min)
            if abs(report.alt_min_m - wanted_min) > 1e-3:
                report.error = f"{min_name} stays {report.alt_min_m:g} (sent {wanted_min:g})"
                return report
    except LinkError as exc:
        report.error = str(exc)
        return report
    report.ok = True
    return report
