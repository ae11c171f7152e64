"""Issue 14.6: the setpoint rate figure beside what the vehicle echoes (POSITION_TARGET_LOCAL_NED).

The controller flies two fake vehicles (wall-clock `time_boot_ms`, so one instant is 5 s): one
echoes the target it follows, one refuses the stream. The echo columns and summary report what
came back, not what was sent.
"""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.controller.flight_helpers import (
    RUN_TIMEOUT_S,
    SIM_SPEED,
    needs_flight_sim,
    run_args,
    sim,
)
from tests.mavlink.fake_vehicle import FakeConfig, FakeVehicle
from tests.ports import free_udp_port
from uavctl.controller import RunConfig, run_controller
from uavctl.recording import load_run
from uavctl.simlaunch import launch_homes

SCENARIO = Path(__file__).parent / "e2e-low.toml"


def test_echoed_setpoints_are_reported_beside_the_sent_rate(tmp_path: Path) -> None:
    homes = launch_homes(SCENARIO)
    ports = [free_udp_port() for _ in homes]
    fakes = [
        FakeVehicle(port, FakeConfig(system_id=k + 1, home=home, echo_targets=(k == 0)))
        for k, (port, home) in enumerate(zip(ports, homes, strict=True))
    ]
    try:
        result = run_controller(
            RunConfig(
                scenario_path=SCENARIO,
                planner_spec="kmeans",
                vehicles=[f"udpin:127.0.0.1:{p}" for p in ports],
                out_dir=tmp_path / "run",
                instants=1,
                live=False,
                require_fence=False,  # the fake vehicle speaks no mission (fence) protocol
            )
        )
    finally:
        for fake in fakes:
            fake.close()
    s = result.summary
    assert s["completed"], s
    row = load_run(tmp_path / "run").rows[0]
    sent = float(row["uav0_setpoint_rate_hz"])
    echoed = float(row["uav0_echo_rate_hz"])
    assert sent >= 10.0 and 5.0 <= echoed <= 2 * 20.0  # the fake echoes at its 20 Hz position rate
    assert float(row["uav0_echo_error_m"]) < 0.01  # it follows exactly what was commanded
    assert row["uav1_echo_rate_hz"] == "" and row["uav1_echo_error_m"] == ""  # refused: unknown
    assert s["setpoint_echo_rate_hz"][0]["mean"] > 0
    assert s["setpoint_echo_rate_hz"][1]["mean"] is None
    assert not math.isnan(s["setpoint_rate_hz"][1]["mean"])
    events = [e["event"] for e in load_run(tmp_path / "run").events]
    assert events.count("no_setpoint_echo") == 1


@needs_flight_sim
@pytest.mark.slow
def test_real_vehicles_echo_the_target_they_fly(tmp_path: Path) -> None:
    """flight_sim (PX4, airborne) streams POSITION_TARGET_LOCAL_NED when the controller asks:
    the echo columns are filled and the echoed target is the commanded one. Step setpoints: a hop
    flown on a trajectory echoes the moving reference, not the commanded point
    (tests/controller/test_trajectory_flight.py checks that echo)."""
    out = tmp_path / "run"
    with sim(tmp_path, airborne_alt_m=120.0) as s:
        proc = subprocess.run(
            run_args(s.urls, out, "--setpoints", "step", instants=2),
            capture_output=True,
            text=True,
            timeout=RUN_TIMEOUT_S,
        )
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = load_run(out)
    assert record.summary is not None and record.summary["completed"]
    assert "no_setpoint_echo" not in [e["event"] for e in record.events]
    for j in range(record.n_uavs):
        rates = record.column(f"uav{j}_echo_rate_hz")
        errors = record.column(f"uav{j}_echo_error_m")
        print(f"uav{j}: echo rate {rates} Hz (wall), echo error {errors} m")
        # 10 Hz of vehicle time, per wall second at the simulator's speed factor
        assert np.all(rates > 5.0), rates
        assert np.all(rates < 2 * 10.0 * SIM_SPEED), rates
        assert np.all(errors < 0.05), errors  # float32 on the wire, one frame conversion
        assert record.summary["setpoint_echo_rate_hz"][j]["mean"] > 5.0
        assert record.summary["setpoint_echo_error_m"][j]["max"] < 0.05
