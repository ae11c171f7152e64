"""Parameters a ground station can list, read and set (PARAM_REQUEST_LIST / _READ / PARAM_SET).

Names are PX4-style for both flavours (plus ArduPilot's WPNAV_SPEED and the flavour's fence action
parameter); integer parameters travel as the flavour does it (PX4 bytewise in the float field).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

if TYPE_CHECKING:
    from flight_sim.mavlink_endpoint import MavlinkVehicle

M = mavutil.mavlink

GCS_LOSS_ACTIONS = {"none": 0, "hold": 1, "rtl": 2, "land": 3}


@dataclass
class Params:
    """Settings of one vehicle that are not controller gains. Timeouts are sim seconds."""

    takeoff_alt_m: float = 2.5
    rtl_alt_m: float = 30.0
    offboard_loss_timeout_s: float = 1.0
    gcs_loss_timeout_s: float = 5.0
    gcs_loss_action: int = GCS_LOSS_ACTIONS["hold"]
    # The flavour's own fence action number (PX4 GF_ACTION / ArduPilot FENCE_ACTION); None = the
    # flavour's default.
    fence_action: int | None = None
    # Default acceptance radius of mission waypoints whose param 2 is 0 (PX4 NAV_ACC_RAD).
    acceptance_radius_m: float = 2.0
    # Fence altitude limits above home, metres; 0 = off (PX4 GF_MAX_VER_DIST, ArduPilot
    # FENCE_ALT_MAX / FENCE_ALT_MIN).
    fence_alt_max_m: float = 0.0
    fence_alt_min_m: float = 0.0


@dataclass(slots=True)
class ParamSpec:
    get: Callable[[], float]
    set: Callable[[float], None]
    low: float
    high: float
    is_int: bool = False


def param_name(param_id: str | bytes) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return param_id.split("\0", 1)[0]


class ParamTable:
    """The parameter protocol of one vehicle."""

    def __init__(self, ep: MavlinkVehicle) -> None:
        self._ep = ep
        self.specs = self._build_specs()
        self.names = list(self.specs)

    def _build_specs(self) -> dict[str, ParamSpec]:
        ep = self._ep
        g = ep.autopilot.gains
        pr = ep.params
        profile = ep.profile

        def attr(obj: object, name: str, low: float, high: float, is_int: bool = False):
            def setter(value: float) -> None:
                setattr(obj, name, int(value) if is_int else value)
                if name == "rtl_alt_m":
                    ep.autopilot.rtl_altitude_m = value

            return ParamSpec(lambda: float(getattr(obj, name)), setter, low, high, is_int)

        def cm_per_s(obj: object, name: str, low_m_s: float, high_m_s: float) -> ParamSpec:
            # ArduPilot's WPNAV_SPEED is in cm/s; it sets the same limit as MPC_XY_VEL_MAX
            return ParamSpec(
                lambda: 100.0 * float(getattr(obj, name)),
                lambda value: setattr(obj, name, value / 100.0),
                100.0 * low_m_s,
                100.0 * high_m_s,
                False,
            )

        if pr.fence_action is None:
            pr.fence_action = profile.default_fence_action
        actions = profile.fence_actions
        alt_params = {profile.fence_alt_max_param: attr(pr, "fence_alt_max_m", 0.0, 10000.0)}
        if profile.fence_alt_min_param is not None:
            alt_params[profile.fence_alt_min_param] = attr(pr, "fence_alt_min_m", 0.0, 10000.0)
        return {
            "MPC_XY_VEL_MAX": attr(g, "max_speed_h_mps", 0.5, 20.0),
            "WPNAV_SPEED": cm_per_s(g, "max_speed_h_mps", 0.5, 20.0),
            "MPC_Z_VEL_MAX_UP": attr(g, "max_speed_up_mps", 0.5, 8.0),
            "MPC_Z_VEL_MAX_DN": attr(g, "max_speed_down_mps", 0.5, 4.0),
            "MPC_TILTMAX_AIR": attr(g, "max_tilt_deg", 5.0, 45.0),
            "MPC_ACC_HOR_MAX": attr(g, "max_accel_h_mps2", 0.5, 8.0),
            "MPC_LAND_SPEED": attr(g, "land_speed_mps", 0.2, 2.0),
            "MPC_TKO_SPEED": attr(g, "takeoff_speed_mps", 0.3, 5.0),
            "MPC_XY_P": attr(g, "pos_p_h", 0.0, 3.0),
            "MPC_Z_P": attr(g, "pos_p_v", 0.0, 3.0),
            "MPC_XY_VEL_P_ACC": attr(g, "vel_p_h", 0.0, 6.0),
            "MPC_XY_VEL_I_ACC": attr(g, "vel_i_h", 0.0, 3.0),
            "MPC_Z_VEL_P_ACC": attr(g, "vel_p_v", 0.0, 10.0),
            "MPC_Z_VEL_I_ACC": attr(g, "vel_i_v", 0.0, 5.0),
            "MC_ROLL_P": attr(g, "att_p", 0.0, 12.0),
            "MC_YAW_P": attr(g, "yaw_p", 0.0, 5.0),
            "MPC_THR_HOVER": attr(g, "hover_throttle", 0.1, 0.8),
            "MIS_TAKEOFF_ALT": attr(pr, "takeoff_alt_m", 0.5, 1000.0),
            "RTL_RETURN_ALT": attr(pr, "rtl_alt_m", 2.0, 1000.0),
            # Sim seconds; wide bounds since the defaults scale with --speed.
            "COM_OF_LOSS_T": attr(pr, "offboard_loss_timeout_s", 0.1, 100000.0),
            "COM_DL_LOSS_T": attr(pr, "gcs_loss_timeout_s", 0.5, 100000.0),
            "NAV_DLL_ACT": attr(pr, "gcs_loss_action", 0, 3, is_int=True),
            "NAV_ACC_RAD": attr(pr, "acceptance_radius_m", 0.05, 200.0),
            profile.fence_action_param: attr(
                pr, "fence_action", min(actions), max(actions), is_int=True
            ),
            **alt_params,
        }

    def send(self, index: int) -> None:
        ep = self._ep
        name = self.names[index]
        spec = self.specs[name]
        value = spec.get()
        if spec.is_int:
            param_type = M.MAV_PARAM_TYPE_INT32
            value = ep.profile.encode_int_param(int(value))
        else:
            param_type = M.MAV_PARAM_TYPE_REAL32
        ep.send(
            ep.mav_out.param_value_encode(
                name.encode("ascii"), value, param_type, len(self.names), index
            )
        )

    def handle_request_list(self, msg: mavlink2.MAVLink_message) -> None:
        for index in range(len(self.names)):
            self.send(index)

    def handle_read(self, msg: mavlink2.MAVLink_message) -> None:
        name = param_name(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index < len(self.names):
                self.send(msg.param_index)
        elif name in self.specs:
            self.send(self.names.index(name))

    def handle_set(self, msg: mavlink2.MAVLink_message) -> None:
        ep = self._ep
        name = param_name(msg.param_id)
        spec = self.specs.get(name)
        if spec is None:
            ep.statustext(M.MAV_SEVERITY_WARNING, f"unknown parameter {name[:30]}")
            return
        value = msg.param_value
        if spec.is_int:
            value = ep.profile.decode_int_param(value, msg.param_type)
        if math.isfinite(value) and spec.low <= value <= spec.high:
            spec.set(value)
        else:
            ep.statustext(
                M.MAV_SEVERITY_WARNING, f"{name}: {value:g} outside [{spec.low:g}, {spec.high:g}]"
            )
        self.send(self.names.index(name))
