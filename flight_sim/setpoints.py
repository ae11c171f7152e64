"""Position setpoints: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT -> an autopilot ``Target``.

The type mask is honoured exactly or the setpoint is rejected (counted, STATUSTEXT), never
guessed: x/y or vx/vy as a pair, z or vz, velocities as feed-forward with positions, yaw or yaw
rate; acceleration/force, half pairs, an axis with neither, non-finite values and other frames are
refused. Accepted targets go through the fence before the autopilot sees them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from flight_sim.autopilot import Phase, Target, wrap_pi
from flight_sim.modes import TRACKING, Mode

if TYPE_CHECKING:
    from flight_sim.mavlink_endpoint import MavlinkVehicle

M = mavutil.mavlink

# Type-mask groups (pymavlink's named bits).
TM_POS = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
)
TM_VEL = (
    M.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
)
TM_ACC = (
    M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)
_XY = M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
_VXY = M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
LOCAL_FRAMES = frozenset(
    {
        M.MAV_FRAME_LOCAL_NED,
        M.MAV_FRAME_LOCAL_OFFSET_NED,
        M.MAV_FRAME_BODY_OFFSET_NED,
        M.MAV_FRAME_BODY_NED,
    }
)
GLOBAL_AMSL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
GLOBAL_RELATIVE_FRAMES = frozenset(
    {M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
)


class Setpoints:
    """The latest setpoint of one vehicle and when it came (sim seconds)."""

    def __init__(self, ep: MavlinkVehicle) -> None:
        self._ep = ep
        self.last_s = -math.inf
        self.target: Target | None = None

    def streaming(self) -> bool:
        ep = self._ep
        return ep.sim_time_s - self.last_s <= ep.params.offboard_loss_timeout_s

    def followed(self) -> Target | None:
        """The external target the autopilot flies now (the POSITION_TARGET_* echo), or None.

        Only in the tracking mode (OFFBOARD / GUIDED) while it tracks: a setpoint stored in HOLD,
        one a landed GUIDED copter waits on, or one dropped for a failsafe is not being followed,
        so nothing is reported as if it were. A fence-clamped target is echoed clamped.
        """
        ep = self._ep
        ap = ep.autopilot
        if ep.failed or ep.mode not in TRACKING or not ap.armed or ap.phase is not Phase.TRACK:
            return None
        return ap.target

    def _reject(self, why: str) -> None:
        ep = self._ep
        ep.counters.rejected_setpoints += 1
        ep.statustext(M.MAV_SEVERITY_WARNING, f"setpoint rejected: {why}", key="setpoint")

    def handle_local(self, msg: mavlink2.MAVLink_message) -> None:
        frame = msg.coordinate_frame
        if frame not in LOCAL_FRAMES:
            self._reject(f"frame {frame}")
            return
        target = self._target_from_mask(
            msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), msg.yaw, msg.yaw_rate
        )
        if target is None:
            return
        state = self._ep.vehicle.state
        if frame in (M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_NED):
            cos_y, sin_y = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
            if target.north_m is not None and target.east_m is not None:
                fwd, right = target.north_m, target.east_m
                target.north_m = state.north_m + fwd * cos_y - right * sin_y
                target.east_m = state.east_m + fwd * sin_y + right * cos_y
            fwd, right = target.v_north_mps, target.v_east_mps
            target.v_north_mps = fwd * cos_y - right * sin_y
            target.v_east_mps = fwd * sin_y + right * cos_y
            if target.down_m is not None:
                target.down_m += state.down_m
        elif frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
            if target.north_m is not None and target.east_m is not None:
                target.north_m += state.north_m
                target.east_m += state.east_m
            if target.down_m is not None:
                target.down_m += state.down_m
        self._accept(target)

    def handle_global(self, msg: mavlink2.MAVLink_message) -> None:
        frame = msg.coordinate_frame
        if frame not in GLOBAL_AMSL_FRAMES and frame not in GLOBAL_RELATIVE_FRAMES:
            self._reject(f"frame {frame}")
            return
        mask = msg.type_mask
        position = (math.nan, math.nan, math.nan)
        vehicle = self._ep.vehicle
        if (mask & TM_POS) != TM_POS:
            lat_deg, lon_deg = msg.lat_int * 1e-7, msg.lon_int * 1e-7
            if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
                self._reject("lat/lon out of range")
                return
            alt_amsl_m = msg.alt if frame in GLOBAL_AMSL_FRAMES else msg.alt + vehicle.home.alt_m
            if math.isfinite(alt_amsl_m):
                position = vehicle.frame.ned_from_geodetic(lat_deg, lon_deg, alt_amsl_m)
        target = self._target_from_mask(
            mask, position, (msg.vx, msg.vy, msg.vz), msg.yaw, msg.yaw_rate
        )
        if target is not None:
            self._accept(target)

    def _target_from_mask(
        self,
        mask: int,
        position: tuple[float, float, float],
        velocity: tuple[float, float, float],
        yaw_rad: float,
        yaw_rate_rps: float,
    ) -> Target | None:
        """A Target for the type mask, or None (rejected) for what cannot be honoured."""
        pos_bits = mask & TM_POS
        vel_bits = mask & TM_VEL
        if (mask & TM_ACC) != TM_ACC:
            self._reject("acceleration/force not supported")
            return None
        xy_pos = pos_bits & _XY
        xy_vel = vel_bits & _VXY
        # Each axis pair needs both or neither; an axis needs a position or a velocity.
        if xy_pos not in (0, _XY):
            self._reject("x and y must be set together")
            return None
        if xy_vel not in (0, _VXY):
            self._reject("vx and vy must be set together")
            return None
        use_xy = xy_pos == 0
        use_z = not (pos_bits & M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
        use_vxy = xy_vel == 0
        use_vz = not (vel_bits & M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
        if not (use_xy or use_vxy) or not (use_z or use_vz):
            self._reject("each axis needs a position or a velocity")
            return None
        used: list[float] = []
        if use_xy:
            used += position[:2]
        if use_z:
            used.append(position[2])
        if use_vxy:
            used += velocity[:2]
        if use_vz:
            used.append(velocity[2])
        use_yaw = not (mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
        use_yaw_rate = not (mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE) and not use_yaw
        if use_yaw:
            used.append(yaw_rad)
        if use_yaw_rate:
            used.append(yaw_rate_rps)
        if not all(math.isfinite(v) and abs(v) < 1e7 for v in used):
            self._reject("non-finite or huge value")
            return None
        return Target(
            north_m=position[0] if use_xy else None,
            east_m=position[1] if use_xy else None,
            down_m=position[2] if use_z else None,
            v_north_mps=velocity[0] if use_vxy else 0.0,
            v_east_mps=velocity[1] if use_vxy else 0.0,
            v_down_mps=velocity[2] if use_vz else 0.0,
            yaw_rad=wrap_pi(yaw_rad) if use_yaw else None,
            yaw_rate_rps=yaw_rate_rps if use_yaw_rate else None,
        )

    def _accept(self, target: Target) -> None:
        ep = self._ep
        if target.yaw_rad is None and target.yaw_rate_rps is None:
            target.yaw_rad = ep.vehicle.state.yaw_rad
        target = ep.fence.clamp_target(target)
        self.target = target
        self.last_s = ep.sim_time_s
        if ep.mode in TRACKING and ep.autopilot.armed and not ep.failed:
            if ep.mode is Mode.GUIDED and ep.vehicle.state.on_ground:
                return  # ArduPilot: a landed copter takes off with NAV_TAKEOFF first
            ep.autopilot.track(target)
