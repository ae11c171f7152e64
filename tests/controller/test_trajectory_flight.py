"""Trajectory setpoints over real UDP: the controller's Fleet streams position + velocity
feed-forward (SET_POSITION_TARGET_LOCAL_NED, POSITION_VELOCITY_MASK) to a real flight_sim
vehicle, which follows it (its echoed target carries the velocity) and arrives at the goal."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from tests.controller.flight_helpers import E2E_SCENARIO, needs_flight_sim, sim
from uavctl.fleet import Fleet
from uavctl.flight_phases import take_off
from uavctl.mavlink import FleetLink, ScenarioFrame, SetpointStreamer, VehicleSpec
from uavctl.mavlink.commands import POSITION_VELOCITY_MASK
from uavctl.recording import RunRecorder
from uavctl.scenario import load_scenario
from uavctl.trajectory import MotionLimits

pytestmark = [needs_flight_sim, pytest.mark.slow]

SPEED = 4.0  # sim speed factor: the vehicle clock runs 4× the wall clock
ALTITUDE_M = 120.0


def test_vehicle_flies_the_streamed_trajectory_and_arrives(tmp_path: Path) -> None:
    scenario = load_scenario(E2E_SCENARIO)
    o = scenario.origin
    frame = ScenarioFrame(o.latitude_deg, o.longitude_deg, o.altitude_m)
    with sim(tmp_path, speed=SPEED, airborne_alt_m=ALTITUDE_M) as s:
        link = FleetLink([VehicleSpec.parse(s.urls[0])], tlog_path=tmp_path / "traffic.tlog")
        streamer = SetpointStreamer(rate_hz=20.0)
        recorder = RunRecorder(tmp_path / "run", 1, 2)
        try:
            link.wait_heartbeats(15.0)
            fleet = Fleet(
                link,
                streamer,
                recorder,
                frame,
                altitude_m=ALTITUDE_M,
                lost_timeout_s=3.0,
                flavour=None,
                speed_limit_m_s=15.0,
                note=lambda _text: None,
                read_accel_limit=True,
            )
            fleet.connect()
            (v,) = fleet.vehicles
            assert v.accel_limit_m_s2 == pytest.approx(5.0)  # flight_sim's MPC_ACC_HOR_MAX
            assert v.echoes  # it streams the target it follows (POSITION_TARGET_LOCAL_NED)
            take_off(fleet, streamer, ALTITUDE_M, timeout_s=60.0, tick=fleet.tick)
            for _ in range(20):  # a few ticks: the clock has a rate
                fleet.tick()
                time.sleep(0.05)
            start = fleet.reported_xyz(v)
            goal = (start[0] + 30.0, start[1] + 40.0, ALTITUDE_M)  # 50 m, north-east
            limits = MotionLimits(max_speed_h_m_s=10.0, max_accel_m_s2=v.accel_limit_m_s2)
            now_s = fleet.clock.now_s()
            trajectory = fleet.send_trajectory(
                v, goal, start, limits=limits, arrive_by_s=now_s + 5.0, lead_s=0.4
            )
            assert v.commanded_xyz_m == goal  # what is scored: the goal, not the reference
            echoed_speeds, peak_speed = [], 0.0
            deadline = time.monotonic() + 60.0
            while fleet.clock.now_s() < trajectory.arrival_s + 3.0:
                assert time.monotonic() < deadline, "vehicle clock did not advance"
                fleet.tick()
                state = v.link.state()
                peak_speed = max(peak_speed, math.hypot(state.vn_m_s, state.ve_m_s))
                echo = v.link.latest_message("POSITION_TARGET_LOCAL_NED")
                if echo is not None:
                    echoed_speeds.append(math.hypot(echo.vx, echo.vy))
                time.sleep(0.02)
            end = fleet.reported_xyz(v)
        finally:
            streamer.close()
            link.close()
    # it flew the feed-forward (the vehicle echoes the velocity of the target it follows) ...
    assert max(echoed_speeds) > 5.0, max(echoed_speeds)
    assert max(echoed_speeds) <= limits.max_speed_h_m_s + 1e-3
    # ... at about the profile's speed (above it while it catches up its lag, below the vehicle's
    # own limit), and arrived
    assert 7.0 < peak_speed < 15.0, peak_speed
    assert math.dist(end, goal) < 1.0, (end, goal)
    # what went over the wire: position + velocity targets (the tlog of the link)
    from uavctl.tlog_track import read_tlog

    sent = [
        m
        for m in read_tlog(tmp_path / "traffic.tlog")
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and m.type_mask == POSITION_VELOCITY_MASK
    ]
    assert len(sent) > 20
    assert max(math.hypot(m.vx, m.vy) for m in sent) > 5.0


def test_run_streams_trajectories_and_scores_the_commanded_goal(tmp_path: Path) -> None:
    """`uavctl run --setpoints trajectory` end to end: hops that continue a
    vehicle's motion go out as position + velocity, the rows still score the clamped setpoint."""
    import subprocess

    from tests.controller.flight_helpers import RUN_TIMEOUT_S, run_args
    from uavctl.recording import load_run

    out = tmp_path / "run"
    with sim(tmp_path, speed=SPEED, airborne_alt_m=ALTITUDE_M) as s:
        cmd = run_args(s.urls, out, "--setpoints", "trajectory", instants=6)
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = load_run(out)
    summary = record.summary
    assert summary is not None and summary["completed"], summary
    assert summary["setpoints"] == "trajectory" and record.run["setpoints"] == "trajectory"
    print("trajectory hops", summary["trajectory_hops"], "errors", summary["position_error_m"])
    assert summary["trajectory_hops"] >= 1
    from uavctl.tlog_track import read_tlog

    masks = {
        m.type_mask
        for m in read_tlog(out / "traffic.tlog")
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    }
    assert POSITION_VELOCITY_MASK in masks
    for j in range(record.n_uavs):  # the error is the distance to the commanded (clamped) goal
        cmd_xyz = [record.column(f"uav{j}_cmd_{a}_m") for a in "xyz"]
        end_xyz = [record.column(f"uav{j}_{a}_m") for a in "xyz"]
        dist = sum((c - e) ** 2 for c, e in zip(cmd_xyz, end_xyz, strict=True)) ** 0.5
        assert dist == pytest.approx(record.column(f"uav{j}_error_m"), abs=1e-6)
