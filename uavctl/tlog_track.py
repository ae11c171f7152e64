"""Reading a flight back from a MAVLink tlog: vehicle positions at instant boundaries.

The telemetry is decoded by `uavctl.mavlink.telemetry.apply_message`, the decoder the controller
uses live (same positions, homes and restart rule). Instant 0 is found in the log itself when the
log holds the controller's setpoints (a tlog written by `uavctl run`, or by MAVProxy routing the
controller's traffic) or the vehicles' echo of them (POSITION_TARGET_LOCAL_NED): during the
transit the setpoints change every tick (a carrot), during the instants once per instant, so
instant 0 starts at the first setpoint change followed by changes one and two instants later.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.replay_checks import ReplayError
from uavctl.scenario import Scenario

MS_PER_S = 1000.0
SETPOINT_CHANGE_M = 0.5  # a new target this far from the previous one is a new setpoint
# SET_POSITION_TARGET_LOCAL_NED type_mask bits of a target without velocity feed-forward
_VELOCITY_IGNORED = 8 | 16 | 32  # POSITION_TARGET_TYPEMASK_VX/VY/VZ_IGNORE
GRID_TOLERANCE = 0.2  # of an instant: a change counts as "one instant later" within this
END_GRACE_FRACTION = 0.04  # of an instant: a log ending this close to its last end covers it


TlogError = ReplayError  # a tlog that cannot be read as a flight of the scenario


@dataclass
class TlogTrack:
    """Vehicle positions sampled from a tlog at instant boundaries (scenario frame)."""

    sysids: list[int]  # UAV order
    xyz_m: np.ndarray  # (T, M, 3) at the end of each instant
    start_s: float  # reference vehicle time (time_boot_ms / 1000) at the start of instant 0
    vehicle_time_end_s: np.ndarray  # (T,) reference vehicle time of each sample
    source: str  # "local" (LOCAL_POSITION_NED + HOME_POSITION) or "global"
    start_xyz_m: np.ndarray  # (M, 3) at the start of instant 0
    alignment: str = ""  # how start_s was found


def read_tlog(path: Path) -> list[Any]:
    from pymavlink import mavutil

    wanted = [
        "HEARTBEAT",
        "LOCAL_POSITION_NED",
        "GLOBAL_POSITION_INT",
        "HOME_POSITION",
        "SET_POSITION_TARGET_LOCAL_NED",
        "POSITION_TARGET_LOCAL_NED",
    ]
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    msgs: list[Any] = []
    try:
        while (msg := conn.recv_match(type=wanted)) is not None:
            msgs.append(msg)
    finally:
        conn.close()
    return msgs


def setpoint_change_times_ms(msgs: Sequence[Any], sysids: Sequence[int]) -> list[float]:
    """Reference vehicle times (ms) at which any vehicle's position target changed.

    Targets are the controller's SET_POSITION_TARGET_LOCAL_NED (to `target_system`) or, when the
    log has none, the vehicles' POSITION_TARGET_LOCAL_NED echo; times are the reference vehicle's
    (first of `sysids`) latest time_boot_ms before the message, in log order. A target with
    velocity feed-forward right after another one is a sample of one trajectory
    (`uavctl run --setpoints trajectory`), not a new setpoint: of the controller's targets only
    the switch to a trajectory counts (the echo does not say which targets had one)."""
    kinds = [("SET_POSITION_TARGET_LOCAL_NED", "target_system"), ("POSITION_TARGET_LOCAL_NED", "")]
    for mtype, target_field in kinds:
        last: dict[int, tuple[float, float, float]] = {}
        following: dict[int, bool] = {}  # the last target had velocity feed-forward
        ref_ms: float | None = None
        changes: list[float] = []
        for m in msgs:
            t = m.get_type()
            if (
                t in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")
                and m.get_srcSystem() == sysids[0]
            ):
                ref_ms = float(m.time_boot_ms)
            elif t == mtype and ref_ms is not None:
                sysid = getattr(m, target_field) if target_field else m.get_srcSystem()
                if sysid not in sysids:
                    continue
                xyz = (float(m.x), float(m.y), float(m.z))
                prev = last.get(sysid)
                on_path = target_field != "" and not (m.type_mask & _VELOCITY_IGNORED)
                was_on_path = following.get(sysid, False)
                following[sysid] = on_path
                moved = prev is None or math.dist(prev, xyz) > SETPOINT_CHANGE_M
                if (on_path and not was_on_path) or (not on_path and moved):
                    changes.append(ref_ms)
                last[sysid] = xyz
        if changes:
            return sorted(changes)
    return []


def instant0_from_setpoints(changes_ms: Sequence[float], instant_ms: float) -> float | None:
    """Start of instant 0 (ms) from setpoint change times, or None when no instant grid shows.

    Changes within `GRID_TOLERANCE` of an instant of each other form a group (the vehicles'
    setpoints of one instant). Instant 0 is the first group that is short (not the dense carrot
    of the transit) and followed by groups one and two instants later (or by the end of the
    stream). Its time is refined to the earliest of the grid's groups minus k instants: each
    setpoint leaves at least as late as its instant started.
    """
    tol = GRID_TOLERANCE * instant_ms
    groups: list[list[float]] = []
    for c in changes_ms:
        if groups and c - groups[-1][-1] <= tol:
            groups[-1].append(c)
        else:
            groups.append([c])
    starts = [g[0] for g in groups]
    spans = [g[-1] - g[0] for g in groups]
    for k, t0 in enumerate(starts):
        if spans[k] > tol:
            continue
        later = starts[k + 1 : k + 3]
        if not later:
            continue
        if all(abs(c - t0 - (i + 1) * instant_ms) <= tol for i, c in enumerate(later)):
            grid = [t0]
            for c in starts[k + 1 :]:
                n = round((c - t0) / instant_ms)
                if n >= 1 and abs(c - t0 - n * instant_ms) <= tol:
                    grid.append(c - n * instant_ms)
            return min(grid)
    return None


def track_from_tlog(
    tlog: str | Path,
    scenario: Scenario,
    instants: int | None = None,
    start_s: float | None = None,
    sysids: Sequence[int] | None = None,
    source: str = "auto",
) -> TlogTrack:
    """Sample every vehicle's position at t0 + (t+1)·instant_s in vehicle time.

    The clock is the first vehicle's `time_boot_ms`. When the clock first reaches a boundary, in
    log order, each vehicle's latest position is taken — what a controller reading the same
    stream would have seen. `source`: "local" = LOCAL_POSITION_NED mapped through the latest
    HOME_POSITION (what `uavctl run` scores), "global" = GLOBAL_POSITION_INT (AMSL altitude),
    "auto" = local where every vehicle sent HOME_POSITION, else global. Default t0 (`start_s`
    None): the start of instant 0 found from the setpoints in the log; when the log has none,
    the first clock time at which every vehicle has a position.
    """
    from uavctl.mavlink import ScenarioFrame
    from uavctl.mavlink.telemetry import VehicleState, apply_message

    path = Path(tlog)
    if not path.exists():
        raise TlogError(f"{path}: no such tlog")
    msgs = read_tlog(path)
    positions = ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")
    with_position = sorted({m.get_srcSystem() for m in msgs if m.get_type() in positions})
    sysids = list(with_position if sysids is None else sysids)
    absent = [s for s in sysids if s not in with_position]
    if absent:
        raise TlogError(f"{path}: no position messages from system id(s) {absent}")
    if len(sysids) != scenario.n_uavs:
        raise TlogError(
            f"{path}: {len(sysids)} vehicles with positions (system ids {sysids}) but scenario "
            f"{scenario.name!r} has {scenario.n_uavs} UAVs; pick them with --sysid"
        )
    homes = {m.get_srcSystem() for m in msgs if m.get_type() == "HOME_POSITION"}
    if source == "auto":
        source = "local" if all(s in homes for s in sysids) else "global"
    if source not in ("local", "global"):
        raise TlogError(f"position source {source!r}; known: auto, local, global")
    if source == "local" and not all(s in homes for s in sysids):
        raise TlogError(
            f"{path}: no HOME_POSITION from system id(s) {[s for s in sysids if s not in homes]}"
            " (needed to place LOCAL_POSITION_NED); use --source global"
        )

    s = scenario
    frame = ScenarioFrame(s.origin.latitude_deg, s.origin.longitude_deg, s.origin.altitude_m)
    index = {sysid: j for j, sysid in enumerate(sysids)}
    instant_ms = s.instant_s * MS_PER_S
    alignment = "--start-s"
    t0_ms = None if start_s is None else start_s * MS_PER_S
    if t0_ms is None:
        t0_ms = instant0_from_setpoints(setpoint_change_times_ms(msgs, sysids), instant_ms)
        alignment = "setpoints (first change on the instant grid)"
        if t0_ms is None:
            alignment = "first time every vehicle reported a position (no setpoints in the log)"
    n_max = instants if instants is not None else s.instants
    states = {sysid: VehicleState(sysid) for sysid in sysids}
    latest: list[tuple[float, float, float] | None] = [None] * len(sysids)
    samples: list[list[tuple[float, float, float]]] = []
    sample_ms: list[float] = []
    start: list[tuple[float, float, float]] | None = None  # positions at t0
    last_ms: float | None = None  # vehicle time of the reference vehicle's last position
    for m in msgs:
        sysid = m.get_srcSystem()
        mtype = m.get_type()
        if sysid not in index or mtype in ("SET_POSITION_TARGET_LOCAL_NED",):
            continue
        j = index[sysid]
        before = states[sysid]
        st = states[sysid] = apply_message(before, m, 0.0)
        if st.reboot_count != before.reboot_count and j == 0:
            raise TlogError(
                f"{path}: system id {sysid} restarted (time_boot_ms {before.time_boot_ms} → "
                f"{st.time_boot_ms}); pass --sysid with a reference vehicle that did not"
            )
        if source == "local" and mtype == "LOCAL_POSITION_NED" and st.home is not None:
            latest[j] = frame.vehicle_frame(st.home).ned_to_xyz(st.north_m, st.east_m, st.down_m)
        elif source == "global" and mtype == "GLOBAL_POSITION_INT":
            latest[j] = frame.geodetic_to_xy(st.lat_deg, st.lon_deg, st.alt_msl_m)
        if j != 0 or mtype not in positions:
            continue
        now_ms = float(m.time_boot_ms)  # both position messages carry the vehicle clock
        last_ms = now_ms
        if t0_ms is None and all(p is not None for p in latest):
            t0_ms = now_ms
        if t0_ms is None:
            continue
        if start is None and now_ms >= t0_ms and all(p is not None for p in latest):
            start = [p for p in latest if p is not None]
        while len(samples) < n_max and now_ms >= t0_ms + (len(samples) + 1) * instant_ms:
            if any(p is None for p in latest):
                raise TlogError(
                    f"{path}: at vehicle time {now_ms / MS_PER_S:.3f} s not every vehicle has "
                    "reported a position; pass a later --start-s"
                )
            samples.append([p for p in latest if p is not None])
            sample_ms.append(now_ms)
        if len(samples) >= n_max:
            break
    if t0_ms is None:
        raise TlogError(f"{path}: not every vehicle in {sysids} reported a position")
    if not samples:
        raise TlogError(
            f"{path}: the log ends before the first instant is complete (start "
            f"{t0_ms / MS_PER_S:.3f} s, instant {s.instant_s:g} s)"
        )
    # A run's own log closes when its last instant ends; a start found one telemetry sample
    # late puts that end just past the log's last position: take it if it is that close.
    if (
        instants is not None
        and len(samples) == instants - 1
        and last_ms is not None
        and last_ms >= t0_ms + instants * instant_ms - END_GRACE_FRACTION * instant_ms
        and all(p is not None for p in latest)
    ):
        samples.append([p for p in latest if p is not None])
        sample_ms.append(last_ms)
    if instants is not None and len(samples) < instants:
        raise TlogError(
            f"{path}: --instants {instants} asked, the log covers {len(samples)} from start "
            f"{t0_ms / MS_PER_S:.3f} s"
        )
    return TlogTrack(
        sysids,
        np.array(samples),
        t0_ms / MS_PER_S,
        np.array(sample_ms) / MS_PER_S,
        source,
        np.array(start if start is not None else samples[0]),
        alignment,
    )
