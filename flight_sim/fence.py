"""Geofence: the box given on the command line, and the fence plan uploaded with the mission
protocol (MAV_MISSION_TYPE_FENCE: inclusion/exclusion polygons and circles, a return point).

The box (and its altitude band) clamps every target: setpoints, reposition, take-off height;
velocity targets stop at its faces. The uploaded plan is enforced as an autopilot does: when the
vehicle is outside every inclusion zone (if there are any) or inside an exclusion zone, the
flavour's fence action (PX4 GF_ACTION / ArduPilot FENCE_ACTION) runs once per breach, and
DO_REPOSITION / mission targets outside it are refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pymavlink import mavutil

from flight_sim.autopilot import Phase, Target
from flight_sim.modes import Mode

if TYPE_CHECKING:
    from flight_sim.mavlink_endpoint import MavlinkVehicle

M = mavutil.mavlink


@dataclass(slots=True)
class Fence:
    """An axis-aligned box in one vehicle's home NED frame, with an altitude band above home."""

    north_min_m: float
    north_max_m: float
    east_min_m: float
    east_max_m: float
    alt_min_m: float
    alt_max_m: float

    def clamp(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        return (
            min(max(north_m, self.north_min_m), self.north_max_m),
            min(max(east_m, self.east_min_m), self.east_max_m),
            -min(max(-down_m, self.alt_min_m), self.alt_max_m),
        )


@dataclass(slots=True)
class Zone:
    """One fence zone in the home NED frame: a polygon (vertices) or a circle (centre, radius)."""

    inclusion: bool
    vertices_ne_m: list[tuple[float, float]] = field(default_factory=list)
    centre_ne_m: tuple[float, float] | None = None
    radius_m: float = 0.0

    def contains(self, north_m: float, east_m: float) -> bool:
        if self.centre_ne_m is not None:
            cn, ce = self.centre_ne_m
            return math.hypot(north_m - cn, east_m - ce) <= self.radius_m
        inside = False
        pts = self.vertices_ne_m
        j = len(pts) - 1
        for i in range(len(pts)):
            ni, ei = pts[i]
            nj, ej = pts[j]
            if (ei > east_m) != (ej > east_m):
                n_cross = ni + (east_m - ei) * (nj - ni) / (ej - ei)
                if north_m < n_cross:
                    inside = not inside
            j = i
        return inside


@dataclass
class FencePlan:
    zones: list[Zone] = field(default_factory=list)
    return_point_ned_m: tuple[float, float, float] | None = None

    def allows(self, north_m: float, east_m: float) -> bool:
        inclusions = [z for z in self.zones if z.inclusion]
        if inclusions and not any(z.contains(north_m, east_m) for z in inclusions):
            return False
        return not any(z.contains(north_m, east_m) for z in self.zones if not z.inclusion)


class FenceGuard:
    """The fence of one vehicle: the box (``config.fence``) and the uploaded plan."""

    def __init__(self, ep: MavlinkVehicle, box: Fence | None) -> None:
        self._ep = ep
        self.box = box
        self.plan = FencePlan()
        self.breached = False
        self.breaches = 0
        self._above_alt_min = False  # the minimum altitude applies once it was reached

    # --- the box -------------------------------------------------------------------------------
    def report_clamp(self) -> None:
        ep = self._ep
        ep.counters.fence_clamps += 1
        ep.statustext(M.MAV_SEVERITY_WARNING, "geofence: target clamped", key="fence")

    def takeoff_height_m(self, height_m: float) -> float:
        box = self.box
        if box is not None and height_m > box.alt_max_m:
            self.report_clamp()
            return box.alt_max_m
        return height_m

    def clamp_target(self, target: Target) -> Target:
        box = self.box
        if box is None:
            return target
        clamped = False
        if target.north_m is not None and target.east_m is not None:
            n, e, _ = box.clamp(target.north_m, target.east_m, 0.0)
            clamped = (n, e) != (target.north_m, target.east_m)
            target.north_m, target.east_m = n, e
        if target.down_m is not None:
            _, _, d = box.clamp(0.0, 0.0, target.down_m)
            clamped = clamped or d != target.down_m
            target.down_m = d
        if clamped:
            self.report_clamp()
        return target

    def limit_velocity(self) -> None:
        """Velocity targets: stop the components that would leave the box."""
        box = self.box
        ep = self._ep
        target = ep.autopilot.target
        if box is None or ep.autopilot.phase is not Phase.TRACK:
            return
        s = ep.vehicle.state
        clamped = False
        if target.north_m is None:
            if (s.north_m >= box.north_max_m and target.v_north_mps > 0) or (
                s.north_m <= box.north_min_m and target.v_north_mps < 0
            ):
                target.v_north_mps = 0.0
                clamped = True
            if (s.east_m >= box.east_max_m and target.v_east_mps > 0) or (
                s.east_m <= box.east_min_m and target.v_east_mps < 0
            ):
                target.v_east_mps = 0.0
                clamped = True
        if target.down_m is None:
            alt_m = -s.down_m
            if (alt_m >= box.alt_max_m and target.v_down_mps < 0) or (
                alt_m <= box.alt_min_m and target.v_down_mps > 0
            ):
                target.v_down_mps = 0.0
                clamped = True
        if clamped:
            self.report_clamp()

    # --- the uploaded plan ---------------------------------------------------------------------
    def allows(self, north_m: float, east_m: float) -> bool:
        return self.plan.allows(north_m, east_m)

    def check_breach(self) -> None:
        """Run the fence action when the vehicle leaves the plan's area (once per breach)."""
        ep = self._ep
        params = ep.params
        alt_max_m, alt_min_m = params.fence_alt_max_m, params.fence_alt_min_m
        if not self.plan.zones and alt_max_m <= 0.0 and alt_min_m <= 0.0:
            self.breached = False
            return
        s = ep.vehicle.state
        alt_m = -s.down_m
        if alt_min_m > 0.0 and alt_m >= alt_min_m:
            self._above_alt_min = True
        elif not ep.autopilot.armed:
            self._above_alt_min = False
        inside = (
            self.plan.allows(s.north_m, s.east_m)
            and not (alt_max_m > 0.0 and alt_m > alt_max_m)
            and not (alt_min_m > 0.0 and self._above_alt_min and alt_m < alt_min_m)
        )
        if inside:
            self.breached = False
            return
        if self.breached:
            return
        self.breached = True
        self.breaches += 1
        airborne = ep.autopilot.armed and not s.on_ground
        action = ep.profile.fence_action(int(ep.params.fence_action or 0))
        if not airborne or action == "none" or ep.mode in (Mode.LAND, Mode.RTL):
            ep.statustext(M.MAV_SEVERITY_CRITICAL, "geofence breached")
            return
        mode = {"hold": Mode.HOLD, "rtl": Mode.RTL, "land": Mode.LAND}[action]
        ep.set_mode(mode)
        ep.statustext(M.MAV_SEVERITY_CRITICAL, f"geofence breached: {mode.value}")
