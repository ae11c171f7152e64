"""Failsafes and autopilot events, checked every ``FAILSAFE_CHECK_S`` sim seconds.

Offboard setpoints lost -> hold (COM_OF_LOSS_T); ArduPilot GUIDED velocity targets expire;
GCS/controller heartbeat lost while airborne -> NAV_DLL_ACT (COM_DL_LOSS_T); geofence (box
velocity limits, uploaded-plan breaches). Timeouts are sim seconds (see ``flight_sim/runner.py``
for how their defaults follow ``--speed``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from flight_sim.autopilot import Phase
from flight_sim.link import COMPONENT_ID
from flight_sim.modes import Mode
from flight_sim.params import GCS_LOSS_ACTIONS

if TYPE_CHECKING:
    from flight_sim.mavlink_endpoint import MavlinkVehicle

M = mavutil.mavlink
FAILSAFE_CHECK_S = 0.1
_LOSS_MODES = {1: Mode.HOLD, 2: Mode.RTL, 3: Mode.LAND}


class Failsafes:
    def __init__(self, ep: MavlinkVehicle) -> None:
        self._ep = ep
        self.last_gcs_heartbeat_s: float | None = None
        self.gcs_lost = False

    def handle_heartbeat(self, msg: mavlink2.MAVLink_message) -> None:
        ep = self._ep
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (ep.system_id, COMPONENT_ID):
            self.last_gcs_heartbeat_s = ep.sim_time_s
            if self.gcs_lost:
                self.gcs_lost = False
                ep.statustext(M.MAV_SEVERITY_INFO, "GCS link regained")

    def check(self) -> None:
        ep = self._ep
        ap = ep.autopilot
        profile = ep.profile
        events = ap.pop_events()
        if events.takeoff_complete and ep.mode is Mode.TAKEOFF and profile.after_takeoff_mode:
            ep.mode = profile.after_takeoff_mode
        if events.landed:
            ep.statustext(M.MAV_SEVERITY_INFO, "landed, disarmed")
            ep.navigator.on_landed()
            if profile.after_landing_mode is not None:
                ep.mode = profile.after_landing_mode
        ep.update_landed_state()
        airborne = ap.armed and not ep.vehicle.state.on_ground
        setpoints = ep.setpoints
        # Offboard: setpoints stopped -> hold.
        if ep.mode is Mode.OFFBOARD and not setpoints.streaming():
            if ap.armed:
                ap.hold()
            ep.mode = Mode.HOLD
            ep.statustext(M.MAV_SEVERITY_WARNING, "offboard setpoints lost: hold")
        # ArduPilot GUIDED: velocity targets expire (position targets persist).
        if (
            ep.mode is Mode.GUIDED
            and ap.phase is Phase.TRACK
            and ap.target.north_m is None
            and not setpoints.streaming()
        ):
            ap.hold()
        # GCS / controller heartbeat lost.
        last = self.last_gcs_heartbeat_s
        if (
            last is not None
            and not self.gcs_lost
            and airborne
            and ep.sim_time_s - last > ep.params.gcs_loss_timeout_s
        ):
            self.gcs_lost = True
            action = ep.params.gcs_loss_action
            if action != GCS_LOSS_ACTIONS["none"]:
                target_mode = _LOSS_MODES[action]
                ep.set_mode(target_mode)
                ep.statustext(M.MAV_SEVERITY_WARNING, f"GCS link lost: {target_mode.value}")
        ep.fence.limit_velocity()
        ep.fence.check_breach()
