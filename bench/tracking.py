"""End-of-instant tracking error of step vs trajectory setpoints, offline: JSBSim + the flight_sim
autopilot fly a learned policy's hop sequences, no MAVLink, no wall clock.

    python bench/tracking.py [--scenario scenarios/large.toml] [--planner dqn:dqn-fleet]
                             [--uavs 10] [--instants 50] [--accel 5] [--lead-s 0.6]

The planner plans the scenario's walk on its own positions (as `uavctl eval` does); its actions
(one scenario step in a direction, or stay) are then flown one UAV at a time on one airborne
F450 each: every instant, `--latency-s` after its start (the controller scores the previous
instant first), the hop start → start + step is commanded from the vehicle's position then, and
the error is |position − goal| at the instant's end (what `uavctl run` records as `error_m`).
Compared side by side on the same hops: `step` (the goal as a position setpoint, repeated: the
autopilot's own braking law) and `trajectory` (`uavctl run --setpoints trajectory`: hops that
continue the vehicle's motion on a `SegmentTrajectory` with velocity feed-forward sampled
`--lead-s` ahead, the others as `step`), optionally `trajectory-all` (every hop on a
trajectory). Errors are split by the kind of hop (same direction as the previous one, a turn, a
reversal, a stay, a start from a stay), which is what decides them (docs/controller.md).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

# `python bench/tracking.py` puts bench/ first on the path, where bench/flight_sim.py (a
# benchmark) would shadow the flight_sim package
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from flight_sim.autopilot import Autopilot, Gains, Target  # noqa: E402
from flight_sim.vehicle import CONTROL_DT_S, Geodetic, Vehicle  # noqa: E402
from uavctl.trajectory import MotionLimits, SegmentTrajectory, continues_motion  # noqa: E402

SETPOINT_EVERY = 6  # control ticks (120 Hz) per setpoint: 20 Hz, the controller's rate
HOME = Geodetic(48.4634, -123.3117, 30.0)
ALTITUDE_M = 200.0
OPPOSITE = {"left": "right", "right": "left", "forward": "backward", "backward": "forward"}


def policy_hops(
    scenario_name: str, planner_spec: str, uavs: int, instants: int
) -> tuple[np.ndarray, list[dict]]:
    """(instants, uavs) action indices of the planner on the scenario's walk, and its bundle's
    action table (name, dx, dy per index)."""
    import json

    from uavctl.evaluation import channel_seeds
    from uavctl.planners import initial_uav_positions, make_planner, planning_context
    from uavctl.scenario import load_scenario

    scenario = load_scenario(scenario_name)
    context = planning_context(scenario)
    planner = make_planner(planner_spec, context, scenario)
    walk_seed, _ = channel_seeds(scenario, None)
    ue = scenario.ue_trajectory(instants, walk_seed)
    stored = getattr(getattr(planner, "bundle", None), "initial_uav_xy_m", None)
    xy = np.asarray(stored, float) if stored is not None else initial_uav_positions(context, ue[0])
    planner.reset(xy.copy())
    actions = []
    for t in range(instants):
        xy = np.asarray(planner.plan(ue[t], xy.copy(), t), float)
        actions.append(np.asarray(planner.chosen_actions()).copy())
    bundle_dir = planner.policy_bundle().path  # a dqn planner: one step in a direction, or stay
    table = json.loads((bundle_dir / "policy.json").read_text())["actions"]
    return np.array(actions)[:, :uavs], table


def hop_kinds(names: list[str]) -> list[str]:
    out, prev = [], None
    for a in names:
        if a == "stay":
            out.append("stay")
        elif prev is None or prev == "stay":
            out.append("from-stay")
        elif a == prev:
            out.append("same")
        elif OPPOSITE.get(prev) == a:
            out.append("reversal")
        else:
            out.append("turn")
        prev = a
    return out


def fly(
    hops_ne_m: list[tuple[float, float]],
    mode: str,
    *,
    instant_s: float,
    step_m: float,
    limits: MotionLimits,
    lead_s: float,
    latency_s: float,
    gains: Gains,
) -> list[float]:
    """One vehicle flies the hops (north, east metres per instant); end-of-instant errors (m)."""
    vehicle = Vehicle(HOME, airborne_alt_m=ALTITUDE_M)
    ap = Autopilot(gains=gains)
    ap.update(CONTROL_DT_S, vehicle.state)
    ap.start_airborne()
    t_s, tick = 0.0, 0
    setter: Callable[[float], Target] | None = None

    def run_to(end_s: float) -> None:
        nonlocal t_s, tick
        while t_s < end_s - 1e-9:
            if setter is not None and tick % SETPOINT_EVERY == 0:
                ap.track(setter(t_s))
            vehicle.set_motors(ap.update(CONTROL_DT_S, vehicle.state))
            vehicle.step()
            t_s += CONTROL_DT_S
            tick += 1

    run_to(3.0)  # settle after the airborne start
    errors = []
    for k, (dn, de) in enumerate(hops_ne_m):
        start_of_instant = 3.0 + k * instant_s
        run_to(start_of_instant + latency_s)
        s = vehicle.state
        start = (s.north_m, s.east_m, s.down_m)
        goal = [s.north_m + dn, s.east_m + de, -ALTITUDE_M]
        d = math.dist(goal, start)
        if d > step_m:  # the controller's clamp: one step from the reported position (3-D)
            goal = [a + (b - a) * step_m / d for a, b in zip(start, goal, strict=True)]
        g = (goal[0], goal[1], goal[2])
        velocity = (s.v_north_mps, s.v_east_mps, s.v_down_mps)
        on_path = mode == "trajectory-all" or (
            mode == "trajectory" and continues_motion(velocity, start, g)
        )
        if on_path:
            u = [b - a for a, b in zip(start, g, strict=True)]
            norm = math.sqrt(sum(c * c for c in u)) or 1.0
            v0 = sum(c * w for c, w in zip(u, velocity, strict=True)) / norm
            tr = SegmentTrajectory(
                start,
                g,
                t0_s=t_s,
                limits=limits,
                arrive_by_s=start_of_instant + instant_s,
                v0_along_m_s=v0,
            )

            def setter(now_s: float, tr: SegmentTrajectory = tr) -> Target:
                at = tr.sample(now_s + lead_s)
                (n, e, dd), (vn, ve, vd) = at.position_m, at.velocity_m_s
                return Target(n, e, dd, vn, ve, vd, yaw_rad=0.0)
        else:

            def setter(_now_s: float, g: tuple[float, float, float] = g) -> Target:
                return Target(north_m=g[0], east_m=g[1], down_m=g[2], yaw_rad=0.0)

        run_to(start_of_instant + instant_s)
        s = vehicle.state
        errors.append(math.dist(g, (s.north_m, s.east_m, s.down_m)))
    return errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/large.toml")
    parser.add_argument("--planner", default="dqn:dqn-fleet")
    parser.add_argument("--uavs", type=int, default=10, help="UAVs whose hops are flown")
    parser.add_argument("--instants", type=int, default=50)
    parser.add_argument("--accel", type=float, default=5.0, help="trajectory m/s² (the vehicle's)")
    parser.add_argument("--vehicle-accel", type=float, default=5.0, help="MPC_ACC_HOR_MAX, m/s²")
    parser.add_argument("--lead-s", type=float, default=0.6)
    parser.add_argument("--latency-s", type=float, default=0.15)
    parser.add_argument("--modes", nargs="+", default=["step", "trajectory"])
    args = parser.parse_args()
    from uavctl.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    step_m, instant_s = scenario.uav_step_m, scenario.instant_s
    actions, action_table = policy_hops(args.scenario, args.planner, args.uavs, args.instants)
    table = {a["index"]: a for a in action_table}
    # scenario x = east, y = north: action (dx, dy) → NED (north, east)
    hops = [
        [(step_m * table[int(a)]["dy"], step_m * table[int(a)]["dx"]) for a in actions[:, j]]
        for j in range(actions.shape[1])
    ]
    kinds = [
        kind
        for j in range(actions.shape[1])
        for kind in hop_kinds([table[int(a)]["name"] for a in actions[:, j]])
    ]
    speed_limit = 1.5 * step_m / instant_s  # uavctl.fleet.SPEED_LIMIT_MARGIN
    gains = Gains(max_speed_h_mps=speed_limit, max_accel_h_mps2=args.vehicle_accel)
    limits = MotionLimits(max_speed_h_m_s=step_m / instant_s, max_accel_m_s2=args.accel)
    print(
        f"{args.planner} on {scenario.name}: {actions.shape[1]} UAVs × {args.instants} hops, "
        f"vehicle {speed_limit:g} m/s / {args.vehicle_accel:g} m/s², trajectory "
        f"{limits.max_speed_h_m_s:g} m/s / {args.accel:g} m/s², lead {args.lead_s:g} s"
    )
    counts = {k: kinds.count(k) for k in ("same", "turn", "reversal", "stay", "from-stay")}
    print("hops: " + ", ".join(f"{k} {n}" for k, n in counts.items()))
    means = {}
    for mode in args.modes:
        t0 = time.process_time()
        errors = np.array(
            [
                e
                for h in hops
                for e in fly(
                    h,
                    mode,
                    instant_s=instant_s,
                    step_m=step_m,
                    limits=limits,
                    lead_s=args.lead_s,
                    latency_s=args.latency_s,
                    gains=gains,
                )
            ]
        )
        means[mode] = float(errors.mean())
        by_kind = "  ".join(
            f"{k} {errors[np.array(kinds) == k].mean():.1f}" for k in counts if counts[k]
        )
        print(
            f"{mode:15s} mean {errors.mean():5.2f} m  p90 {np.percentile(errors, 90):5.1f}  "
            f"max {errors.max():5.1f}   by hop: {by_kind}   ({time.process_time() - t0:.0f} s CPU)"
        )
    if "step" in means:
        for mode, m in means.items():
            if mode != "step":
                print(f"{mode} / step: {m / means['step']:.3f}")


if __name__ == "__main__":
    main()
