"""Unit tests of the pure autopilot on a small rigid-body quadcopter model (no JSBSim)."""

from __future__ import annotations

import math

from flight_sim.autopilot import (
    GRAVITY_MPS2,
    MIX_PITCH,
    MIX_ROLL,
    MIX_YAW,
    Autopilot,
    Gains,
    Phase,
    PositionController,
    Target,
    VehicleState,
)

DT_S = 1.0 / 120.0
MASS_KG = 1.4
ARM_M = 0.1651
INERTIA_KGM2 = (0.019, 0.019, 0.025)
HOVER_THROTTLE = 0.414
# Thrust of one motor grows with throttle squared; hover at HOVER_THROTTLE.
THRUST_COEFF_N = MASS_KG * GRAVITY_MPS2 / (4.0 * HOVER_THROTTLE**2)
YAW_TORQUE_PER_N_M = 0.02
MOTOR_LAG_S = 0.06


class QuadModel:
    """A rigid quadcopter with first-order motor lag; small-angle attitude kinematics."""

    def __init__(self, down_m: float = 0.0, on_ground: bool = True) -> None:
        self.s = VehicleState(down_m=down_m, on_ground=on_ground)
        self.throttle = [HOVER_THROTTLE if not on_ground else 0.0] * 4

    def step(self, motors: tuple[float, float, float, float]) -> VehicleState:
        s = self.s
        alpha = DT_S / (MOTOR_LAG_S + DT_S)
        for i in range(4):
            self.throttle[i] += alpha * (motors[i] - self.throttle[i])
        thrust = [THRUST_COEFF_N * u * u for u in self.throttle]
        roll_torque = ARM_M * sum(t * m for t, m in zip(thrust, MIX_ROLL, strict=True))
        pitch_torque = ARM_M * sum(t * m for t, m in zip(thrust, MIX_PITCH, strict=True))
        yaw_torque = YAW_TORQUE_PER_N_M * sum(t * m for t, m in zip(thrust, MIX_YAW, strict=True))
        s.roll_rate_rps += roll_torque / INERTIA_KGM2[0] * DT_S
        s.pitch_rate_rps += pitch_torque / INERTIA_KGM2[1] * DT_S
        s.yaw_rate_rps += yaw_torque / INERTIA_KGM2[2] * DT_S
        s.roll_rad += s.roll_rate_rps * DT_S
        s.pitch_rad += s.pitch_rate_rps * DT_S
        s.yaw_rad += s.yaw_rate_rps * DT_S
        total_n = sum(thrust)
        # Body z thrust rotated into NED (yaw, pitch, roll).
        cr, sr = math.cos(s.roll_rad), math.sin(s.roll_rad)
        cp, sp = math.cos(s.pitch_rad), math.sin(s.pitch_rad)
        cy, sy = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
        a_n = -(cy * sp * cr + sy * sr) * total_n / MASS_KG
        a_e = -(sy * sp * cr - cy * sr) * total_n / MASS_KG
        a_d = GRAVITY_MPS2 - cp * cr * total_n / MASS_KG
        s.v_north_mps += a_n * DT_S
        s.v_east_mps += a_e * DT_S
        s.v_down_mps += a_d * DT_S
        s.north_m += s.v_north_mps * DT_S
        s.east_m += s.v_east_mps * DT_S
        s.down_m += s.v_down_mps * DT_S
        if s.down_m >= 0.0:
            s.down_m = 0.0
            s.v_north_mps = s.v_east_mps = 0.0
            s.v_down_mps = min(s.v_down_mps, 0.0)
            s.on_ground = True
        else:
            s.on_ground = False
        return s


def fly(controller: PositionController, model: QuadModel, target: Target, seconds: float):
    """Fly for ``seconds``; returns the max horizontal speed (m/s) and max tilt (deg) seen."""
    max_speed = 0.0
    max_tilt = 0.0
    for _ in range(int(seconds / DT_S)):
        motors = controller.compute(DT_S, model.s, target)
        assert all(0.0 <= u <= 1.0 for u in motors)
        s = model.step(motors)
        max_speed = max(max_speed, math.hypot(s.v_north_mps, s.v_east_mps))
        max_tilt = max(max_tilt, math.degrees(max(abs(s.roll_rad), abs(s.pitch_rad))))
    return max_speed, max_tilt


def test_hover_holds_position() -> None:
    controller = PositionController()
    model = QuadModel(down_m=-10.0, on_ground=False)
    fly(controller, model, Target(north_m=0.0, east_m=0.0, down_m=-10.0, yaw_rad=0.0), 5.0)
    s = model.s
    assert math.dist((s.north_m, s.east_m, s.down_m), (0.0, 0.0, -10.0)) < 0.05


def test_vertical_step_respects_climb_limit() -> None:
    controller = PositionController()
    model = QuadModel(down_m=-10.0, on_ground=False)
    max_climb = 0.0
    target = Target(north_m=0.0, east_m=0.0, down_m=-20.0, yaw_rad=0.0)
    for _ in range(int(10.0 / DT_S)):
        model.step(controller.compute(DT_S, model.s, target))
        max_climb = max(max_climb, -model.s.v_down_mps)
    assert abs(model.s.down_m + 20.0) < 0.1
    # The velocity PI may overshoot the limit briefly, by at most 10 %.
    assert max_climb <= controller.gains.max_speed_up_mps * 1.1


def test_horizontal_step_settles_within_limits() -> None:
    gains = Gains(max_speed_h_mps=8.0, max_tilt_deg=25.0)
    controller = PositionController(gains)
    model = QuadModel(down_m=-10.0, on_ground=False)
    target = Target(north_m=50.0, east_m=30.0, down_m=-10.0, yaw_rad=0.0)
    max_speed, max_tilt = fly(controller, model, target, 15.0)
    s = model.s
    assert math.hypot(s.north_m - 50.0, s.east_m - 30.0) < 0.3
    assert max_speed <= 8.0 * 1.05
    assert max_tilt <= 25.0 + 1.0


def test_yaw_step() -> None:
    controller = PositionController()
    model = QuadModel(down_m=-10.0, on_ground=False)
    fly(controller, model, Target(north_m=0.0, east_m=0.0, down_m=-10.0, yaw_rad=1.5), 6.0)
    assert abs(model.s.yaw_rad - 1.5) < 0.03


def test_velocity_command() -> None:
    controller = PositionController()
    model = QuadModel(down_m=-10.0, on_ground=False)
    fly(controller, model, Target(v_north_mps=3.0, down_m=-10.0, yaw_rad=0.0), 6.0)
    assert abs(model.s.v_north_mps - 3.0) < 0.1
    assert abs(model.s.v_east_mps) < 0.1


def test_reset_clears_integrators() -> None:
    controller = PositionController()
    model = QuadModel(down_m=-10.0, on_ground=False)
    fly(controller, model, Target(north_m=20.0, east_m=0.0, down_m=-10.0), 2.0)
    controller.reset()
    fresh = PositionController()
    state = VehicleState(down_m=-10.0, on_ground=False)
    target = Target(north_m=0.0, east_m=0.0, down_m=-10.0)
    assert controller.compute(DT_S, state, target) == fresh.compute(DT_S, state, target)


def run_autopilot(autopilot: Autopilot, model: QuadModel, seconds: float) -> None:
    for _ in range(int(seconds / DT_S)):
        model.step(autopilot.update(DT_S, model.s))


def test_autopilot_phases_takeoff_hold_land_disarm() -> None:
    autopilot = Autopilot()
    model = QuadModel()
    run_autopilot(autopilot, model, 0.1)
    assert not autopilot.takeoff(10.0), "take-off needs arming first"
    assert autopilot.arm()
    run_autopilot(autopilot, model, 0.5)
    assert model.s.on_ground, "armed idle must not lift off"
    assert autopilot.takeoff(10.0)
    run_autopilot(autopilot, model, 12.0)
    assert autopilot.pop_events().takeoff_complete
    assert autopilot.phase is Phase.TRACK
    assert abs(model.s.down_m + 10.0) < 0.3
    assert not autopilot.disarm(), "disarm in the air must be refused"
    assert not autopilot.arm()
    assert autopilot.land()
    run_autopilot(autopilot, model, 20.0)
    assert autopilot.phase is Phase.DISARMED
    assert autopilot.pop_events().landed


def test_autopilot_return_to_launch() -> None:
    autopilot = Autopilot(rtl_altitude_m=15.0)
    model = QuadModel(down_m=-10.0, on_ground=False)
    run_autopilot(autopilot, model, 0.1)
    autopilot.start_airborne()
    autopilot.track(Target(north_m=30.0, east_m=-20.0, down_m=-10.0))
    run_autopilot(autopilot, model, 10.0)
    assert autopilot.return_to_launch()
    run_autopilot(autopilot, model, 40.0)
    assert autopilot.phase is Phase.DISARMED
    assert math.hypot(model.s.north_m, model.s.east_m) < 1.0


def test_controller_output_stays_in_range_for_huge_targets() -> None:
    controller = PositionController()
    state = VehicleState(down_m=-10.0, on_ground=False)
    motors = controller.compute(DT_S, state, Target(north_m=1e6, east_m=-1e6, down_m=-1e6))
    assert all(0.0 <= u <= 1.0 for u in motors)
