"""The navigator: flies the uploaded mission (PX4 AUTO.MISSION / ArduPilot AUTO) and PX4's orbit
(MAV_CMD_DO_ORBIT), and checks uploaded plans before they are stored.

Mission items flown: NAV_TAKEOFF, NAV_WAYPOINT (param 1 hold s, param 2 acceptance radius m; 0 =
NAV_ACC_RAD), NAV_LOITER_UNLIM, NAV_LOITER_TIME (param 1 s), NAV_RETURN_TO_LAUNCH, NAV_LAND and
DO_CHANGE_SPEED (param 2 m/s). Latitude/longitude 0/0 means "where the vehicle is". A mission
started on the ground takes off first (to the first item's height, at least MIS_TAKEOFF_ALT).
Every finished item is announced with MISSION_ITEM_REACHED, every change of the current item with
MISSION_CURRENT. The navigator runs at the failsafe rate (10 Hz sim time).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink import mavutil

from flight_sim.autopilot import Phase, Target, wrap_pi
from flight_sim.fence import FencePlan, Zone
from flight_sim.mission_protocol import GLOBAL_INT_FRAMES, PlanItem
from flight_sim.modes import Mode

if TYPE_CHECKING:
    from flight_sim.mavlink_endpoint import MavlinkVehicle

M = mavutil.mavlink

NAV_ITEMS = frozenset(
    {
        M.MAV_CMD_NAV_WAYPOINT,
        M.MAV_CMD_NAV_LOITER_UNLIM,
        M.MAV_CMD_NAV_LOITER_TIME,
        M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        M.MAV_CMD_NAV_LAND,
        M.MAV_CMD_NAV_TAKEOFF,
    }
)
DO_ITEMS = frozenset({M.MAV_CMD_DO_CHANGE_SPEED})
FENCE_ITEMS = frozenset(
    {
        M.MAV_CMD_NAV_FENCE_RETURN_POINT,
        M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
        M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    }
)
RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT})
ALT_ACCEPT_M = 1.0
DEFAULT_ORBIT_SPEED_MPS = 1.0
MIN_ORBIT_RADIUS_M = 1.0
MAX_ORBIT_RADIUS_M = 10_000.0


class Navigator:
    """Mission and orbit execution of one vehicle."""

    def __init__(self, ep: MavlinkVehicle) -> None:
        self._ep = ep
        self.current_seq = 0
        self.finished = False
        self._running = False  # the current item has been started
        self._arrived = False
        self._hold_until_s: float | None = None
        self._takeoff_first = False
        self._climb_to_m = 0.0
        self._orbit: tuple[float, float, float, float, float, int, float] | None = None
        self._last_update_s = 0.0

    # --- validation of uploads (MissionStore's validator) -----------------------------------
    def validate(self, mission_type: int, items: list[PlanItem]) -> int:
        ep = self._ep
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            for it in items:
                if it.command in NAV_ITEMS:
                    if it.frame not in GLOBAL_INT_FRAMES and it.frame not in (
                        M.MAV_FRAME_GLOBAL,
                        M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    ):
                        return M.MAV_MISSION_UNSUPPORTED_FRAME
                    if not (-90.0 <= it.lat_deg <= 90.0):
                        return M.MAV_MISSION_INVALID_PARAM5_X
                    if not (-180.0 <= it.lon_deg <= 180.0):
                        return M.MAV_MISSION_INVALID_PARAM6_Y
                    if not math.isfinite(it.z):
                        return M.MAV_MISSION_INVALID_PARAM7
                elif it.command not in DO_ITEMS and ep.profile.rejects_unknown_items:
                    return M.MAV_MISSION_UNSUPPORTED
            return M.MAV_MISSION_ACCEPTED
        if mission_type == M.MAV_MISSION_TYPE_FENCE:
            try:
                self.fence_plan(items)
            except _PlanError as exc:
                return exc.result
            return M.MAV_MISSION_ACCEPTED
        if all(it.command == M.MAV_CMD_NAV_RALLY_POINT for it in items):
            return M.MAV_MISSION_ACCEPTED
        return M.MAV_MISSION_UNSUPPORTED

    def fence_plan(self, items: list[PlanItem]) -> FencePlan:
        """The zones of a fence upload in this vehicle's NED frame (raises _PlanError)."""
        frame = self._ep.vehicle.frame
        home_alt_m = self._ep.vehicle.home.alt_m
        plan = FencePlan()
        i = 0
        while i < len(items):
            it = items[i]
            if it.command not in FENCE_ITEMS:
                raise _PlanError(M.MAV_MISSION_UNSUPPORTED)
            n, e, _ = frame.ned_from_geodetic(it.lat_deg, it.lon_deg, home_alt_m)
            if it.command == M.MAV_CMD_NAV_FENCE_RETURN_POINT:
                plan.return_point_ned_m = (n, e, -it.z)
                i += 1
            elif it.command in (
                M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
            ):
                if not (math.isfinite(it.param1) and it.param1 > 0):
                    raise _PlanError(M.MAV_MISSION_INVALID_PARAM1)
                inclusion = it.command == M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
                plan.zones.append(Zone(inclusion, centre_ne_m=(n, e), radius_m=it.param1))
                i += 1
            else:
                count = int(it.param1) if math.isfinite(it.param1) else 0
                group = items[i : i + count]
                if (
                    count < 3
                    or len(group) < count
                    or any(g.command != it.command or int(g.param1) != count for g in group)
                ):
                    raise _PlanError(M.MAV_MISSION_INVALID_PARAM1)
                vertices = []
                for g in group:
                    vn, ve, _ = frame.ned_from_geodetic(g.lat_deg, g.lon_deg, home_alt_m)
                    vertices.append((vn, ve))
                inclusion = it.command == M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                plan.zones.append(Zone(inclusion, vertices_ne_m=vertices))
                i += count
        return plan

    def on_stored(self, mission_type: int) -> None:
        ep = self._ep
        if mission_type == M.MAV_MISSION_TYPE_FENCE:
            ep.fence.plan = self.fence_plan(ep.missions.plans[mission_type])
            ep.fence.breached = False
        elif mission_type == M.MAV_MISSION_TYPE_MISSION:
            self.current_seq = self._first_seq()
            self.finished = False
            self._running = False
            ep.streams.send_message(M.MAVLINK_MSG_ID_MISSION_CURRENT)

    # --- state ------------------------------------------------------------------------------
    def _first_seq(self) -> int:
        items = self._ep.missions.mission
        return 1 if self._ep.profile.mission_seq0_is_home and len(items) > 1 else 0

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self._ep.missions.mission):
            return False
        self.current_seq = seq
        self.finished = False
        self._running = False
        return True

    def in_mission_mode(self) -> int:
        return int(self._ep.mode is Mode.MISSION)

    def mission_state(self) -> int:
        if not self._ep.missions.mission:
            return M.MISSION_STATE_NO_MISSION
        if self.finished:
            return M.MISSION_STATE_COMPLETE
        if self._ep.mode is Mode.MISSION:
            return M.MISSION_STATE_ACTIVE if self._running else M.MISSION_STATE_NOT_STARTED
        return M.MISSION_STATE_PAUSED if self._running else M.MISSION_STATE_NOT_STARTED

    @property
    def active(self) -> bool:
        return self._ep.mode in (Mode.MISSION, Mode.ORBIT)

    def stop(self) -> None:
        """Leaving MISSION / ORBIT: the current item restarts when the mission resumes."""
        self._running = False
        self._orbit = None

    def can_start_mission(self) -> bool:
        return bool(self._ep.missions.mission)

    # --- orbit ------------------------------------------------------------------------------
    def start_orbit(
        self, centre_ned_m: tuple[float, float, float], radius_m: float, speed_mps: float, yaw: int
    ) -> bool:
        ep = self._ep
        s = ep.vehicle.state
        if not math.isfinite(radius_m) or radius_m == 0.0:
            here_m = math.hypot(s.north_m - centre_ned_m[0], s.east_m - centre_ned_m[1])
            radius_m = max(MIN_ORBIT_RADIUS_M, here_m)
        if not MIN_ORBIT_RADIUS_M <= abs(radius_m) <= MAX_ORBIT_RADIUS_M:
            return False
        if not math.isfinite(speed_mps) or speed_mps <= 0.0:
            speed_mps = DEFAULT_ORBIT_SPEED_MPS
        speed_mps = min(speed_mps, ep.autopilot.gains.max_speed_h_mps)
        cn, ce, cd = centre_ned_m
        bearing = math.atan2(s.east_m - ce, s.north_m - cn)
        if math.hypot(s.east_m - ce, s.north_m - cn) < 0.1:
            bearing = 0.0
        # Positive radius: clockwise seen from above (north -> east).
        self._last_update_s = ep.sim_time_s
        ep.set_mode(Mode.ORBIT)  # leaves any previous orbit/mission item (stop())
        self._orbit = (cn, ce, cd, radius_m, speed_mps, yaw, bearing)
        self._fly_orbit(0.0)
        return True

    def _fly_orbit(self, dt_s: float) -> None:
        assert self._orbit is not None
        cn, ce, cd, radius_m, speed_mps, yaw_mode, bearing = self._orbit
        r = abs(radius_m)
        direction = 1.0 if radius_m > 0 else -1.0
        bearing = wrap_pi(bearing + direction * speed_mps / r * dt_s)
        self._orbit = (cn, ce, cd, radius_m, speed_mps, yaw_mode, bearing)
        north_m, east_m = cn + r * math.cos(bearing), ce + r * math.sin(bearing)
        # Tangential velocity (feed-forward) of the clockwise/counter-clockwise motion.
        v_n = -direction * speed_mps * math.sin(bearing)
        v_e = direction * speed_mps * math.cos(bearing)
        if yaw_mode == M.ORBIT_YAW_BEHAVIOUR_HOLD_FRONT_TANGENT_TO_CIRCLE:
            yaw = math.atan2(v_e, v_n)
        elif yaw_mode in (
            M.ORBIT_YAW_BEHAVIOUR_HOLD_INITIAL_HEADING,
            M.ORBIT_YAW_BEHAVIOUR_UNCONTROLLED,
        ):
            yaw = None
        else:
            yaw = wrap_pi(bearing + math.pi)  # face the centre (PX4's default)
        ep = self._ep
        target = Target(
            north_m=north_m, east_m=east_m, down_m=cd, v_north_mps=v_n, v_east_mps=v_e,
            yaw_rad=yaw if yaw is not None else ep.vehicle.state.yaw_rad,
        )  # fmt: skip
        ep.autopilot.track(target)

    # --- the mission ----------------------------------------------------------------------
    def update(self) -> None:
        ep = self._ep
        now = ep.sim_time_s
        dt_s = now - self._last_update_s
        self._last_update_s = now
        if ep.mode is Mode.ORBIT:
            if self._orbit is not None and ep.autopilot.armed:
                self._fly_orbit(dt_s)
            return
        if ep.mode is not Mode.MISSION or self.finished or not ep.autopilot.armed or ep.failed:
            return
        items = ep.missions.mission
        if not items:
            return
        # Items that finish at once (DO_*, skipped) run back to back within one update.
        for _ in range(len(items) + 1):
            if self.current_seq >= len(items):
                self._finish()
                return
            it = items[self.current_seq]
            if not self._running:
                self._begin(it)
            if not self._done(it, now):
                return
            self._advance()

    def _position_of(self, it: PlanItem) -> tuple[float, float, float]:
        """The item's NED target: its position, or the vehicle's where lat/lon are 0/0."""
        v = self._ep.vehicle
        s = v.state
        relative = it.frame in RELATIVE_FRAMES
        height_m = it.z if relative else it.z - v.home.alt_m
        if it.x == 0 and it.y == 0:
            return s.north_m, s.east_m, -height_m
        n, e, _ = v.frame.ned_from_geodetic(it.lat_deg, it.lon_deg, v.home.alt_m)
        return n, e, -height_m

    def _begin(self, it: PlanItem) -> None:
        ep = self._ep
        ap = ep.autopilot
        s = ep.vehicle.state
        self._running = True
        self._arrived = False
        self._hold_until_s = None
        self._takeoff_first = False
        cmd = it.command
        if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            if math.isfinite(it.param2) and it.param2 > 0:
                ap.gains.max_speed_h_mps = min(it.param2, 20.0)
            return
        if cmd not in NAV_ITEMS:
            ep.statustext(M.MAV_SEVERITY_INFO, f"mission item {it.seq}: cmd {cmd} skipped")
            return
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            ap.return_to_launch()
            return
        north_m, east_m, down_m = self._position_of(it)
        if cmd == M.MAV_CMD_NAV_LAND:
            if math.hypot(north_m - s.north_m, east_m - s.east_m) > 1.0 and not s.on_ground:
                ap.track(self._target(north_m, east_m, s.down_m))
            else:
                ap.land()
            return
        height_m = -down_m
        if cmd == M.MAV_CMD_NAV_TAKEOFF or s.on_ground:
            height_m = max(height_m, ep.params.takeoff_alt_m)
            self._takeoff_first = cmd != M.MAV_CMD_NAV_TAKEOFF
            self._climb_to_m = ep.fence.takeoff_height_m(height_m)
            if s.on_ground:
                ap.takeoff(self._climb_to_m)
            else:
                ap.track(self._target(s.north_m, s.east_m, -height_m))
            return
        ap.track(self._target(north_m, east_m, down_m))

    def _target(self, north_m: float, east_m: float, down_m: float) -> Target:
        ep = self._ep
        s = ep.vehicle.state
        dn, de = north_m - s.north_m, east_m - s.east_m
        yaw = math.atan2(de, dn) if math.hypot(dn, de) > 2.0 else s.yaw_rad
        target = Target(north_m=north_m, east_m=east_m, down_m=down_m, yaw_rad=yaw)
        return ep.fence.clamp_target(target)

    def _done(self, it: PlanItem, now: float) -> bool:
        ep = self._ep
        ap = ep.autopilot
        s = ep.vehicle.state
        cmd = it.command
        if cmd not in NAV_ITEMS:
            return True
        if cmd in (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LAND):
            if cmd == M.MAV_CMD_NAV_LAND and ap.phase is Phase.TRACK:
                n, e, _ = self._position_of(it)
                if math.hypot(n - s.north_m, e - s.east_m) < 1.0:
                    ap.land()
            return False  # finished by on_landed()
        if ap.phase is Phase.TAKEOFF:
            return False
        north_m, east_m, down_m = self._position_of(it)
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return abs(-s.down_m - self._climb_to_m) < ALT_ACCEPT_M
        if self._takeoff_first:
            # Climbed on the spot: now fly to the item itself.
            self._takeoff_first = False
            ap.track(self._target(north_m, east_m, down_m))
            return False
        if not self._arrived:
            radius_m = it.param2 if it.param2 > 0 else ep.params.acceptance_radius_m
            if math.hypot(north_m - s.north_m, east_m - s.east_m) <= radius_m and abs(
                down_m - s.down_m
            ) <= max(ALT_ACCEPT_M, 0.0):
                self._arrived = True
                ap.track(self._target(north_m, east_m, down_m))
                hold_s = 0.0
                if cmd in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME):
                    hold_s = max(it.param1, 0.0) if math.isfinite(it.param1) else 0.0
                self._hold_until_s = now + hold_s
            else:
                return False
        if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
            return False
        return self._hold_until_s is not None and now >= self._hold_until_s

    def _advance(self) -> None:
        ep = self._ep
        ep.send(ep.mav_out.mission_item_reached_encode(self.current_seq))
        self.current_seq += 1
        self._running = False
        if self.current_seq < len(ep.missions.mission):
            ep.streams.send_message(M.MAVLINK_MSG_ID_MISSION_CURRENT)

    def _finish(self) -> None:
        ep = self._ep
        self.current_seq = len(ep.missions.mission) - 1
        self.finished = True
        self._running = False
        if ep.autopilot.armed and ep.autopilot.phase is Phase.TRACK:
            ep.autopilot.hold()
        ep.statustext(M.MAV_SEVERITY_INFO, "mission finished")
        ep.streams.send_message(M.MAVLINK_MSG_ID_MISSION_CURRENT)

    def on_landed(self) -> None:
        """Touchdown in a mission: a LAND / RTL item is done, and with it the mission."""
        ep = self._ep
        items = ep.missions.mission
        if ep.mode is not Mode.MISSION or self.finished or not items:
            return
        if self.current_seq < len(items) and items[self.current_seq].command in (
            M.MAV_CMD_NAV_LAND,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        ):
            ep.send(ep.mav_out.mission_item_reached_encode(self.current_seq))
            self.current_seq += 1
        self._finish()


class _PlanError(Exception):
    def __init__(self, result: int) -> None:
        super().__init__(result)
        self.result = result
