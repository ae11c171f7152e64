"""The onboard autopilot: a pure cascaded multirotor controller and the flight phases around it.

Nothing here knows JSBSim or MAVLink. ``PositionController.compute(dt, state, target)`` turns a
state and a target into four normalised motor commands through the cascade

    position -> velocity -> acceleration/attitude -> body rates -> motor mixing

with limits on horizontal and vertical speed and on tilt, and integrators that stop growing while
their output saturates. ``Autopilot`` adds the phases a vehicle goes through (disarmed, armed idle,
take-off, tracking/hold, land with disarm on touchdown, return to launch).

Loop rates: ``compute`` is called once per control tick (120 Hz). The outer loops (position and
velocity, i.e. everything up to the acceleration/attitude command) run on every
``OUTER_LOOP_DIVIDER``-th call, so at 60 Hz; between their updates the last roll/pitch/lift
command is held, and the velocity integrators advance by the outer loop's dt
(``OUTER_LOOP_DIVIDER * dt``). The yaw-rate command, the attitude and body-rate loops and the
motor mixing run on every call (120 Hz). ``reset()`` makes the next call an outer-loop update.

Size: ~530 lines, over the project's ~500 on purpose: the cascade and the phases that drive it are
one idea, and ``compute`` is written out inline (the simulator's hot path, see bench/flight_sim.py).

Frames: positions and velocities are NED in the vehicle's home frame (metres, m/s); attitude is
roll/pitch/yaw in radians; body rates are p/q/r in rad/s. Motor order is the F450's engine order:
front-right, aft-left, front-left, aft-right.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

GRAVITY_MPS2 = 9.80665
MOTOR_COUNT = 4
# Mixer signs (roll, pitch, yaw) per motor: FR, AL, FL, AR; positive roll is right wing down,
# positive pitch nose up, positive yaw clockwise seen from above (matching the F450's own mixer).
MIX_ROLL = (-1.0, 1.0, 1.0, -1.0)
MIX_PITCH = (1.0, -1.0, 1.0, -1.0)
MIX_YAW = (1.0, 1.0, -1.0, -1.0)
BRAKE_FRACTION = 0.6
INTEGRATE_BELOW_MPS = 1.0
# The position and velocity loops run on every OUTER_LOOP_DIVIDER-th compute() call (60 Hz at the
# 120 Hz control rate); attitude, rate and mixing run on every call.
OUTER_LOOP_DIVIDER = 2
# Commanded upward specific force stays within [0.2 g, 2 g].
_LIFT_MIN_MPS2 = 0.2 * GRAVITY_MPS2
_LIFT_MAX_MPS2 = 2.0 * GRAVITY_MPS2


@dataclass(slots=True)
class VehicleState:
    """What the autopilot measures. NED metres and m/s in the home frame, radians, rad/s."""

    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0
    v_north_mps: float = 0.0
    v_east_mps: float = 0.0
    v_down_mps: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    roll_rate_rps: float = 0.0
    pitch_rate_rps: float = 0.0
    yaw_rate_rps: float = 0.0
    on_ground: bool = True


@dataclass(slots=True)
class Target:
    """A setpoint. A ``None`` position axis is flown by velocity instead (the velocity fields are
    then the command, otherwise a feed-forward); ``yaw_rad=None`` keeps the yaw it has."""

    north_m: float | None = None
    east_m: float | None = None
    down_m: float | None = None
    v_north_mps: float = 0.0
    v_east_mps: float = 0.0
    v_down_mps: float = 0.0
    yaw_rad: float | None = None
    yaw_rate_rps: float | None = None


@dataclass(slots=True)
class Gains:
    """Limits and gains. Also the parameter set a ground station reads and writes."""

    max_speed_h_mps: float = 10.0
    max_speed_up_mps: float = 3.0
    max_speed_down_mps: float = 2.0
    max_tilt_deg: float = 35.0
    max_accel_h_mps2: float = 5.0
    pos_p_h: float = 1.0
    pos_p_v: float = 1.2
    vel_p_h: float = 2.2
    vel_i_h: float = 0.4
    vel_p_v: float = 4.0
    vel_i_v: float = 2.0
    att_p: float = 7.0
    yaw_p: float = 2.5
    max_yaw_rate_rps: float = 1.5
    rate_p_rp: float = 0.022
    rate_i_rp: float = 0.02
    rate_d_rp: float = 0.0006
    rate_p_yaw: float = 0.12
    rate_i_yaw: float = 0.05
    hover_throttle: float = 0.414
    idle_throttle: float = 0.08
    land_speed_mps: float = 0.7
    takeoff_speed_mps: float = 1.5


_TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi) (written out inline in PositionController.compute)."""
    return (angle_rad + math.pi) % _TWO_PI - math.pi


@dataclass(slots=True)
class _Integrators:
    v_north: float = 0.0
    v_east: float = 0.0
    v_down: float = 0.0
    roll_rate: float = 0.0
    pitch_rate: float = 0.0
    yaw_rate: float = 0.0
    roll_rate_err_prev: float = 0.0
    pitch_rate_err_prev: float = 0.0
    # Outer-loop schedule and its held output (acceleration -> attitude command, upward force).
    outer_countdown: int = 0
    roll_cmd: float = 0.0
    pitch_cmd: float = 0.0
    lift_mps2: float = GRAVITY_MPS2


class PositionController:
    """Cascaded position controller; ``compute`` returns four motor commands in [0, 1].

    Position/velocity loops at 1/``OUTER_LOOP_DIVIDER`` of the call rate, attitude/rate/mixing at
    the call rate (see the module docstring)."""

    def __init__(self, gains: Gains | None = None) -> None:
        self.gains = gains if gains is not None else Gains()
        self._i = _Integrators()

    def reset(self) -> None:
        """Forget integrator state (on arming, on touchdown)."""
        self._i = _Integrators()

    def compute(
        self, dt: float, state: VehicleState, target: Target
    ) -> tuple[float, float, float, float]:
        # Hot path (every vehicle, every tick): locals and inline clamps, min() and wrap_pi()
        # instead of attribute look-ups and calls; the arithmetic is the same as the cascade
        # described above, float for float.
        # The outer loops run on every OUTER_LOOP_DIVIDER-th call and their command is held.
        g = self.gains
        integ = self._i
        yaw = state.yaw_rad
        countdown = integ.outer_countdown
        if countdown > 0:
            # Between outer-loop updates: hold the last attitude/lift command.
            integ.outer_countdown = countdown - 1
            roll_cmd = integ.roll_cmd
            pitch_cmd = integ.pitch_cmd
            lift_mps2 = integ.lift_mps2
        else:
            # Outer loops (position, velocity, acceleration -> attitude) at the outer rate.
            integ.outer_countdown = OUTER_LOOP_DIVIDER - 1
            max_tilt_rad = math.radians(g.max_tilt_deg)
            dt_outer = dt * OUTER_LOOP_DIVIDER
            north_t = target.north_m
            east_t = target.east_m
            down_t = target.down_m
            # Position -> velocity command (P, limited; vertical limits differ up and down).
            if north_t is not None and east_t is not None:
                err_n = north_t - state.north_m
                err_e = east_t - state.east_m
                dist_m = math.hypot(err_n, err_e)
                # P near the target; further out no faster than braking at BRAKE_FRACTION of the
                # acceleration limit allows, so long hops arrive without overshoot.
                speed = g.pos_p_h * dist_m
                brake_speed = math.sqrt(2.0 * BRAKE_FRACTION * g.max_accel_h_mps2 * dist_m)
                if brake_speed < speed:  # min(), inline
                    speed = brake_speed
                scale = speed / dist_m if dist_m > 1e-9 else 0.0
                vn_cmd = err_n * scale + target.v_north_mps
                ve_cmd = err_e * scale + target.v_east_mps
            else:
                vn_cmd = target.v_north_mps
                ve_cmd = target.v_east_mps
            speed_h = math.hypot(vn_cmd, ve_cmd)
            max_speed_h = g.max_speed_h_mps
            if speed_h > max_speed_h:
                scale = max_speed_h / speed_h
                vn_cmd *= scale
                ve_cmd *= scale
            if down_t is not None:
                vd_cmd = g.pos_p_v * (down_t - state.down_m) + target.v_down_mps
            else:
                vd_cmd = target.v_down_mps
            if vd_cmd < -g.max_speed_up_mps:
                vd_cmd = -g.max_speed_up_mps
            elif vd_cmd > g.max_speed_down_mps:
                vd_cmd = g.max_speed_down_mps

            # Velocity -> acceleration (PI, the integrators absorb wind and hover-throttle error).
            en = vn_cmd - state.v_north_mps
            ee = ve_cmd - state.v_east_mps
            ed = vd_cmd - state.v_down_mps
            vel_p_h = g.vel_p_h
            an = vel_p_h * en + integ.v_north
            ae = vel_p_h * ee + integ.v_east
            ad = g.vel_p_v * ed + integ.v_down
            acc_h = math.hypot(an, ae)
            max_acc_h = g.max_accel_h_mps2
            tilt_acc_h = GRAVITY_MPS2 * math.tan(max_tilt_rad)
            if tilt_acc_h < max_acc_h:
                max_acc_h = tilt_acc_h
            if acc_h > max_acc_h:
                scale = max_acc_h / acc_h
                an *= scale
                ae *= scale
            elif -INTEGRATE_BELOW_MPS < en < INTEGRATE_BELOW_MPS and (
                -INTEGRATE_BELOW_MPS < ee < INTEGRATE_BELOW_MPS
            ):
                # Integrate only near the commanded velocity: during a hop's acceleration the
                # integrator would otherwise wind up and overshoot the arrival.
                k = g.vel_i_h * dt_outer
                i_n = integ.v_north + k * en
                i_e = integ.v_east + k * ee
                integ.v_north = -3.0 if i_n < -3.0 else 3.0 if i_n > 3.0 else i_n
                integ.v_east = -3.0 if i_e < -3.0 else 3.0 if i_e > 3.0 else i_e
            # Upward specific force needed; never ask for less than a little positive thrust.
            lift_mps2 = GRAVITY_MPS2 - ad
            if _LIFT_MIN_MPS2 < lift_mps2 < _LIFT_MAX_MPS2:
                i_d = integ.v_down + g.vel_i_v * ed * dt_outer
                integ.v_down = -5.0 if i_d < -5.0 else 5.0 if i_d > 5.0 else i_d
            elif lift_mps2 <= _LIFT_MIN_MPS2:
                lift_mps2 = _LIFT_MIN_MPS2
            else:
                lift_mps2 = _LIFT_MAX_MPS2

            # Acceleration -> attitude, in the heading frame.
            cos_y = math.cos(yaw)
            sin_y = math.sin(yaw)
            a_fwd = an * cos_y + ae * sin_y
            a_right = -an * sin_y + ae * cos_y
            pitch_cmd = -math.atan2(a_fwd, lift_mps2)
            if pitch_cmd < -max_tilt_rad:
                pitch_cmd = -max_tilt_rad
            elif pitch_cmd > max_tilt_rad:
                pitch_cmd = max_tilt_rad
            roll_cmd = math.atan2(a_right * math.cos(pitch_cmd), lift_mps2)
            if roll_cmd < -max_tilt_rad:
                roll_cmd = -max_tilt_rad
            elif roll_cmd > max_tilt_rad:
                roll_cmd = max_tilt_rad
            integ.roll_cmd = roll_cmd
            integ.pitch_cmd = pitch_cmd
            integ.lift_mps2 = lift_mps2
        if target.yaw_rate_rps is not None:
            yaw_rate_cmd = target.yaw_rate_rps
        elif target.yaw_rad is not None:
            yaw_rate_cmd = g.yaw_p * ((target.yaw_rad - yaw + math.pi) % _TWO_PI - math.pi)
        else:
            yaw_rate_cmd = 0.0
        max_yaw_rate = g.max_yaw_rate_rps
        if yaw_rate_cmd < -max_yaw_rate:
            yaw_rate_cmd = -max_yaw_rate
        elif yaw_rate_cmd > max_yaw_rate:
            yaw_rate_cmd = max_yaw_rate

        # Attitude -> body rates; rates -> torque commands (PID on roll/pitch, PI on yaw).
        roll = state.roll_rad
        pitch = state.pitch_rad
        att_p = g.att_p
        ep = att_p * (roll_cmd - roll) - state.roll_rate_rps
        eq = att_p * (pitch_cmd - pitch) - state.pitch_rate_rps
        er = yaw_rate_cmd - state.yaw_rate_rps
        inv_dt = 1.0 / dt if dt > 0.0 else 0.0
        rate_p = g.rate_p_rp
        rate_d = g.rate_d_rp * inv_dt
        roll_u = rate_p * ep + integ.roll_rate + rate_d * (ep - integ.roll_rate_err_prev)
        pitch_u = rate_p * eq + integ.pitch_rate + rate_d * (eq - integ.pitch_rate_err_prev)
        yaw_u = g.rate_p_yaw * er + integ.yaw_rate
        integ.roll_rate_err_prev = ep
        integ.pitch_rate_err_prev = eq
        k_rp = g.rate_i_rp * dt
        i_p = integ.roll_rate + k_rp * ep
        i_q = integ.pitch_rate + k_rp * eq
        i_r = integ.yaw_rate + g.rate_i_yaw * er * dt
        integ.roll_rate = -0.05 if i_p < -0.05 else 0.05 if i_p > 0.05 else i_p
        integ.pitch_rate = -0.05 if i_q < -0.05 else 0.05 if i_q > 0.05 else i_q
        integ.yaw_rate = -0.05 if i_r < -0.05 else 0.05 if i_r > 0.05 else i_r
        roll_u = -0.2 if roll_u < -0.2 else 0.2 if roll_u > 0.2 else roll_u
        pitch_u = -0.2 if pitch_u < -0.2 else 0.2 if pitch_u > 0.2 else pitch_u
        yaw_u = -0.1 if yaw_u < -0.1 else 0.1 if yaw_u > 0.1 else yaw_u

        # Thrust: motor thrust grows about with throttle squared, so invert that about hover.
        tilt_cos = math.cos(roll) * math.cos(pitch)
        if tilt_cos < 0.5:
            tilt_cos = 0.5
        collective = g.hover_throttle * math.sqrt(lift_mps2 / (GRAVITY_MPS2 * tilt_cos))
        # Keep room for the torque commands inside [0, 1] (attitude before altitude).
        headroom = abs(roll_u) + abs(pitch_u) + abs(yaw_u)
        top = 1.0 - headroom
        collective = headroom if collective < headroom else top if collective > top else collective
        fr = collective - roll_u + pitch_u + yaw_u
        al = collective + roll_u - pitch_u + yaw_u
        fl = collective + roll_u + pitch_u - yaw_u
        ar = collective - roll_u - pitch_u - yaw_u
        return (
            0.0 if fr < 0.0 else 1.0 if fr > 1.0 else fr,
            0.0 if al < 0.0 else 1.0 if al > 1.0 else al,
            0.0 if fl < 0.0 else 1.0 if fl > 1.0 else fl,
            0.0 if ar < 0.0 else 1.0 if ar > 1.0 else ar,
        )


class Phase(enum.Enum):
    """Flight phases of the autopilot (the MAVLink layer maps modes onto these)."""

    DISARMED = "disarmed"
    IDLE = "idle"  # armed on the ground, motors at idle
    TAKEOFF = "takeoff"
    TRACK = "track"  # following a target: hold, guided/offboard, reposition
    LAND = "land"
    RTL = "rtl"


# The phases as module constants for Autopilot.update (per tick; see there).
_DISARMED = Phase.DISARMED
_IDLE = Phase.IDLE
_TAKEOFF = Phase.TAKEOFF
_TRACK = Phase.TRACK
_LAND = Phase.LAND
_RTL = Phase.RTL


# Touchdown: on the ground this long while descending slowly means landed.
LANDED_CONFIRM_S = 0.5
TAKEOFF_DONE_TOLERANCE_M = 0.5
LAND_SLOW_HEIGHT_M = 5.0


@dataclass(slots=True)
class Events:
    """One-shot events since the last ``Autopilot.pop_events()``."""

    takeoff_complete: bool = False
    landed: bool = False
    rtl_landing: bool = False


@dataclass
class Autopilot:
    """Flight phases around ``PositionController``. Pure: feed it states, it returns motors."""

    gains: Gains = field(default_factory=Gains)
    rtl_altitude_m: float = 30.0

    def __post_init__(self) -> None:
        self.controller = PositionController(self.gains)
        self.phase = Phase.DISARMED
        self.target = Target()
        self._takeoff_down_m = 0.0
        self._landed_timer_s = 0.0
        self._rtl_stage = 0
        self._events = Events()
        self._last_state = VehicleState()

    # --- commands -------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self.phase is not Phase.DISARMED

    def reset(self) -> None:
        """Back to disarmed with fresh controller state."""
        self.controller.reset()
        self.phase = Phase.DISARMED
        self.target = Target()
        self._events = Events()

    def arm(self) -> bool:
        """Arm; only allowed while disarmed on the ground."""
        if self.phase is not Phase.DISARMED or not self._last_state.on_ground:
            return False
        self.controller.reset()
        self.phase = Phase.IDLE
        return True

    def disarm(self, force: bool = False) -> bool:
        """Disarm; refused in the air unless forced."""
        if self.phase is Phase.DISARMED:
            return True
        if not self._last_state.on_ground and not force:
            return False
        self.phase = Phase.DISARMED
        self.controller.reset()
        return True

    def start_airborne(self) -> None:
        """Armed, holding the current position (for starts in the air)."""
        self.phase = Phase.IDLE
        self.hold()

    def takeoff(self, height_m: float) -> bool:
        """Climb to ``height_m`` above home over the current horizontal position."""
        if self.phase is Phase.DISARMED:
            return False
        s = self._last_state
        self._takeoff_down_m = -abs(height_m)
        self.target = Target(
            north_m=s.north_m, east_m=s.east_m, down_m=self._takeoff_down_m, yaw_rad=s.yaw_rad
        )
        self.phase = Phase.TAKEOFF
        return True

    def hold(self) -> bool:
        """Stop and hold the current position (on the ground: stay idle)."""
        if self.phase is Phase.DISARMED:
            return False
        s = self._last_state
        if self.phase is Phase.IDLE and s.on_ground:
            return True
        self.target = Target(north_m=s.north_m, east_m=s.east_m, down_m=s.down_m, yaw_rad=s.yaw_rad)
        self.phase = Phase.TRACK
        return True

    def track(self, target: Target) -> bool:
        """Follow ``target`` (guided/offboard); from the ground this takes off towards it."""
        if self.phase is Phase.DISARMED:
            return False
        self.target = target
        self.phase = Phase.TRACK
        return True

    def land(self) -> bool:
        """Descend over the current horizontal position; disarms on touchdown."""
        if self.phase is Phase.DISARMED:
            return False
        s = self._last_state
        self.target = Target(
            north_m=s.north_m,
            east_m=s.east_m,
            v_down_mps=self.gains.land_speed_mps,
            yaw_rad=s.yaw_rad,
        )
        self.phase = Phase.LAND
        self._landed_timer_s = 0.0
        return True

    def return_to_launch(self) -> bool:
        """Climb to ``rtl_altitude_m`` (or stay higher), fly home, land."""
        if self.phase is Phase.DISARMED:
            return False
        s = self._last_state
        if s.on_ground:
            return self.disarm()
        self._rtl_stage = 0
        self.target = Target(
            north_m=s.north_m,
            east_m=s.east_m,
            down_m=min(s.down_m, -self.rtl_altitude_m),
            yaw_rad=s.yaw_rad,
        )
        self.phase = Phase.RTL
        return True

    def pop_events(self) -> Events:
        events = self._events
        self._events = Events()
        return events

    # --- the loop -------------------------------------------------------------------------
    def update(self, dt: float, state: VehicleState) -> tuple[float, float, float, float]:
        """One control step: phase logic, then the controller. Returns motor commands."""
        self._last_state = state
        phase = self.phase
        # Tracking is the common phase: test it first, against module constants (each
        # ``Phase.X`` is an enum attribute look-up, ~0.08 us, five of them a tick before).
        if phase is _TRACK:
            return self.controller.compute(dt, state, self.target)
        if phase is _DISARMED:
            return (0.0, 0.0, 0.0, 0.0)
        if phase is _IDLE:
            idle = self.gains.idle_throttle
            return (idle, idle, idle, idle)
        if phase is _TAKEOFF:
            if abs(state.down_m - self._takeoff_down_m) < TAKEOFF_DONE_TOLERANCE_M:
                self.phase = _TRACK
                self._events.takeoff_complete = True
            target = self.target
            # Climb no faster than the take-off speed.
            target_limited = Target(
                north_m=target.north_m,
                east_m=target.east_m,
                down_m=max(
                    target.down_m if target.down_m is not None else 0.0,
                    state.down_m - self.gains.takeoff_speed_mps,
                ),
                yaw_rad=target.yaw_rad,
            )
            return self.controller.compute(dt, state, target_limited)
        if phase is _RTL:
            self._step_rtl(state)
            if self.phase is _LAND:
                return self._step_land(dt, state)
            return self.controller.compute(dt, state, self.target)
        if phase is _LAND:
            return self._step_land(dt, state)
        return self.controller.compute(dt, state, self.target)

    def _step_rtl(self, state: VehicleState) -> None:
        target = self.target
        if (
            self._rtl_stage == 0
            and target.down_m is not None
            and (abs(state.down_m - target.down_m) < 1.0)
        ):
            self._rtl_stage = 1
            self.target = Target(
                north_m=0.0, east_m=0.0, down_m=target.down_m, yaw_rad=target.yaw_rad
            )
        elif (
            self._rtl_stage == 1
            and math.hypot(state.north_m, state.east_m) < 1.0
            and (math.hypot(state.v_north_mps, state.v_east_mps) < 0.5)
        ):
            self._events.rtl_landing = True
            self.land()
            self.target.north_m = 0.0
            self.target.east_m = 0.0

    def _step_land(self, dt: float, state: VehicleState) -> tuple[float, float, float, float]:
        # Fast down to LAND_SLOW_HEIGHT_M, then the gentle landing speed.
        g = self.gains
        self.target.v_down_mps = (
            g.max_speed_down_mps if -state.down_m > LAND_SLOW_HEIGHT_M else g.land_speed_mps
        )
        if state.on_ground and abs(state.v_down_mps) < 0.3:
            self._landed_timer_s += dt
        else:
            self._landed_timer_s = 0.0
        if self._landed_timer_s >= LANDED_CONFIRM_S:
            self.phase = Phase.DISARMED
            self.controller.reset()
            self._events.landed = True
            return (0.0, 0.0, 0.0, 0.0)
        return self.controller.compute(dt, state, self.target)
