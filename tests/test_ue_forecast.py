"""A bundle's UE forecast (`uavctl.policy.ue_forecast`, `uavctl bundle forecast`): the policy
sees each UE at its constant-velocity forecast, read from the walk's past only."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uavctl.planners import make_planner, planning_context
from uavctl.policy import load_bundle
from uavctl.policy.bundle import BundleError
from uavctl.policy.ue_forecast import UEForecast, UEForecastError
from uavctl.scenario import load_scenario
from uavctl.train.export import forecast_bundle

SCENARIO = "scenarios/paper.toml"
GUARD = "policies/dqn-gain-guard"


def test_the_forecast_is_the_mean_velocity_over_the_history_ahead() -> None:
    f = UEForecast(lead_instants=4, history_instants=2).forecaster((100.0, 100.0))
    walk = [np.array([[10.0 + 3.0 * t, 50.0], [90.0, 50.0 - 1.0 * t]]) for t in range(6)]
    assert np.array_equal(f.seen(0, walk[0]), walk[0])  # no history yet: as they are
    assert np.array_equal(f.seen(1, walk[1]), walk[1])
    # from t = W on: x(t) + L · (x(t) − x(t − W)) / W
    np.testing.assert_allclose(f.seen(2, walk[2]), [[16.0 + 12.0, 50.0], [90.0, 48.0 - 4.0]])
    # a repeated instant gives the same forecast; the count is of instants
    np.testing.assert_allclose(f.seen(2, walk[2]), [[28.0, 50.0], [90.0, 44.0]])
    assert f.forecasts == 1
    # clipped to the area: 25 + 12 → 37, and a UE that left the edge stays on it
    fast = [np.array([[20.0 + 40.0 * t, 5.0 - 2.0 * t]]) for t in range(3)]
    g = UEForecast(1, 2).forecaster((100.0, 100.0))
    for t in range(2):
        g.seen(t, fast[t])
    np.testing.assert_allclose(g.seen(2, fast[2]), [[100.0, 0.0]])
    # an earlier instant starts a new run: no history again
    assert np.array_equal(f.seen(0, walk[3]), walk[3])
    # a gap (the snapshot of t − W unknown): as they are
    assert np.array_equal(f.seen(5, walk[5]), walk[5])
    # reset: a new run, from no history
    f.reset()
    assert f.forecasts == 0 and np.array_equal(f.seen(2, walk[2]), walk[2])


CV = "constant-velocity"


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"kind": "kalman", "lead_instants": 5, "history_instants": 10}, "ue_forecast.kind"),
        ({"kind": CV, "lead_instants": 0, "history_instants": 10}, "lead_instants = 0"),
        ({"kind": CV, "lead_instants": 5, "history_instants": 2.5}, "history_instants = 2.5"),
        ({"kind": CV, "lead_instants": True, "history_instants": 3}, "lead_instants = True"),
        ({"kind": CV, "lead_instants": 500, "history_instants": 3}, "lead_instants = 500"),
        ({"kind": CV, "lead_instants": 5}, "history_instants = None"),
        ({"kind": CV, "lead_instants": 5, "history_instants": 3, "w": 1}, "unknown key"),
        (
            {"kind": CV, "lead_instants": 5, "history_instants": 3, "move_gains_on": "past"},
            "move_gains_on = 'past'",
        ),
        (
            {"kind": CV, "lead_instants": 5, "history_instants": 3, "guard_on": 1},
            "guard_on = 1",
        ),
        ("5", "must be an object"),
    ],
)
def test_a_malformed_forecast_is_refused_naming_the_field(
    tmp_path: Path, data: object, message: str
) -> None:
    with pytest.raises(UEForecastError, match=message):
        UEForecast.from_json(data)
    # and on load, naming the bundle's policy.json
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("policy.json", "weights.safetensors"):
        (bad / name).write_bytes((Path(GUARD) / name).read_bytes())
    doc = json.loads((bad / "policy.json").read_text())
    doc["ue_forecast"] = data
    (bad / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match=rf"bad/policy.json: .*{message}"):
        load_bundle(bad)


def test_a_forecast_bundle_flies_the_source_on_the_forecast_ues(tmp_path: Path) -> None:
    """The real shipped guard with a forecast moves as the guard itself does when it is handed
    the forecast UEs (computed here independently), and the first W instants as the guard."""
    out = forecast_bundle(GUARD, tmp_path / "lead", 3, 4, ["test"])
    bundle = load_bundle(out)
    assert bundle.ue_forecast == UEForecast(3, 4)
    assert bundle.action_filter == load_bundle(GUARD).action_filter
    doc = json.loads((out / "policy.json").read_text())
    assert doc["derived_from"]["path"] == GUARD and doc["results"] == {}
    assert doc["derived_from"]["derived_from"]["path"] == "policies/dqn-gain-ens"
    scenario = load_scenario(SCENARIO)
    ctx = planning_context(scenario)
    lead = make_planner(f"dqn:{out}", ctx, scenario)
    plain = make_planner(f"dqn:{GUARD}", ctx, scenario)
    walk = scenario.ue_trajectory(40, 3)
    start = np.array(scenario.launch_xy_m, dtype=np.float64)
    lead.reset(start)
    plain.reset(start)
    uav_lead, uav_plain = start.copy(), start.copy()
    area = np.array([scenario.width_m, scenario.height_m])
    differ = 0
    for t in range(40):
        seen = walk[t] if t < 4 else np.clip(walk[t] + 3 * (walk[t] - walk[t - 4]) / 4, 0, area)
        uav_lead = lead.plan(walk[t], uav_lead, t)
        uav_plain = plain.plan(seen, uav_plain, t)
        np.testing.assert_array_equal(uav_lead, uav_plain)
        differ += int(not np.array_equal(seen, walk[t]))
    assert differ == 36
    # causal: a different future does not change what it did up to t
    other = walk.copy()
    other[20:] = np.flip(other[20:], axis=1)
    again = make_planner(f"dqn:{out}", ctx, scenario)
    again.reset(start)
    first = make_planner(f"dqn:{out}", ctx, scenario)
    first.reset(start)
    u1, u2 = start.copy(), start.copy()
    for t in range(20):
        u1, u2 = first.plan(walk[t], u1, t), again.plan(other[t], u2, t)
        np.testing.assert_array_equal(u1, u2)


def test_forecast_cli_writes_once_and_refuses_a_second_forecast(tmp_path: Path) -> None:
    cli = [sys.executable, "-m", "uavctl", "bundle", "forecast", GUARD]
    out = tmp_path / "lead"
    args = ["--lead-instants", "5", "--history-instants", "10", "--out", str(out)]
    done = subprocess.run([*cli, *args], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    doc = json.loads((out / "policy.json").read_text())
    assert doc["ue_forecast"] == {
        "kind": "constant-velocity",
        "lead_instants": 5,
        "history_instants": 10,
    }
    assert doc["command"] == ["uavctl", "bundle", "forecast", GUARD, *args]
    again = subprocess.run([*cli, *args], capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and "exists and is not empty" in again.stderr
    twice = [sys.executable, "-m", "uavctl", "bundle", "forecast", str(out)]
    twice += ["--lead-instants", "5", "--history-instants", "10", "--out", str(tmp_path / "x")]
    done = subprocess.run(twice, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "ue_forecast" in done.stderr and "set already" in done.stderr
    zero = [*cli, "--lead-instants", "0", "--history-instants", "10", "--out", str(tmp_path / "z")]
    done = subprocess.run(zero, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "ue_forecast.lead_instants = 0" in done.stderr
    assert not (tmp_path / "z").exists()


def test_training_refuses_to_fine_tune_a_forecast_bundle(tmp_path: Path) -> None:
    """Training shows the UEs unforecast: the bundle would learn on inputs it never flies on."""
    from uavctl.train.dqn import _refuse_ue_forecast

    out = forecast_bundle(GUARD, tmp_path / "lead", 5, 10)
    with pytest.raises(ValueError, match=r"lead/policy.json: field ue_forecast = .*dqn-gain-guard"):
        _refuse_ue_forecast(str(out))
    _refuse_ue_forecast(GUARD)  # no forecast: fine


def test_an_ensemble_of_bundles_with_different_forecasts_is_refused(tmp_path: Path) -> None:
    a = forecast_bundle(GUARD, tmp_path / "a", 5, 10)
    scenario = load_scenario(SCENARIO)
    with pytest.raises(BundleError, match="field ue_forecast"):
        make_planner(f"dqn-ensemble:{a},{GUARD}", planning_context(scenario), scenario)


def test_guarding_a_forecast_bundle_keeps_its_forecast(tmp_path: Path) -> None:
    """Forecast then guard is guard then forecast: neither derivation drops the other's field."""
    from uavctl.train.export import guard_bundle

    lead = forecast_bundle("policies/dqn-gain-ens", tmp_path / "lead", 5, 10)
    both = load_bundle(guard_bundle(lead, tmp_path / "lead-guard", 0.5))
    other = load_bundle(forecast_bundle(GUARD, tmp_path / "guard-lead", 5, 10))
    assert both.ue_forecast == other.ue_forecast == UEForecast(5, 10)
    assert both.action_filter == other.action_filter
    doc = json.loads((tmp_path / "lead-guard" / "policy.json").read_text())
    assert doc["derived_from"]["derived_from"]["path"] == "policies/dqn-gain-ens"


def _side_by_side(
    dirs: tuple[Path | str, ...], instants: int
) -> tuple[list, np.ndarray, np.ndarray]:
    """`dqn` planners of these bundles on the paper scenario, reset at its launch points, and
    walk 2 over `instants`: (planners, walk, launch positions)."""
    scenario = load_scenario(SCENARIO)
    ctx = planning_context(scenario)
    planners = [make_planner(f"dqn:{d}", ctx, scenario) for d in dirs]
    uav = np.array(scenario.launch_xy_m, dtype=np.float64)
    for p in planners:
        p.reset(uav)
    return planners, scenario.ue_trajectory(instants, 2), uav


def test_gains_on_the_present_keep_the_rest_on_the_forecast(tmp_path: Path) -> None:
    """`move_gains_on = "present"`: every input but the move gains is the forecast bundle's, and
    the gains (the network's last five inputs, which the guard reads) are the unforecast
    guard's, instant by instant on the real shipped bundle; the moves are the guard's choice
    among those gains."""
    both = load_bundle(forecast_bundle(GUARD, tmp_path / "both", 20, 30))
    now = load_bundle(forecast_bundle(GUARD, tmp_path / "now", 20, 30, move_gains_on="present"))
    assert now.ue_forecast == UEForecast(20, 30, "present") != both.ue_forecast
    doc = json.loads((tmp_path / "now" / "policy.json").read_text())
    assert doc["ue_forecast"]["move_gains_on"] == "present"
    assert (
        "move_gains_on"
        not in json.loads((tmp_path / "both" / "policy.json").read_text())["ue_forecast"]
    )  # the default is not written: bundles from before read the same
    planners, walk, uav = _side_by_side((tmp_path / "now", tmp_path / "both", GUARD), 60)
    differ = 0
    for t in range(60):
        obs_now, obs_both, obs_plain = (p.observation(uav, walk[t], t) for p in planners)
        np.testing.assert_array_equal(obs_now[:, :-5], obs_both[:, :-5])
        np.testing.assert_array_equal(obs_now[:, -5:], obs_plain[:, -5:])
        differ += int(not np.array_equal(obs_now[:, -5:], obs_both[:, -5:]))
        moves = planners[0].plan(walk[t], uav, t)
        expect = now.action_filter.choose(now.q_values(obs_now), obs_now)
        np.testing.assert_array_equal(planners[0].chosen_actions(), expect)
        uav = moves
    assert differ == 60 - 30  # the gains differ once the forecast does (from t = W)


def test_gains_on_the_present_need_an_encoding_that_ends_with_them(tmp_path: Path) -> None:
    motion = "policies/dqn-motion"  # ego v2: no move gains
    with pytest.raises(BundleError, match=r"does not end with the move gains"):
        forecast_bundle(motion, tmp_path / "x", 5, 10, move_gains_on="present")
    assert not (tmp_path / "x").exists()
    cli = [sys.executable, "-m", "uavctl", "bundle", "forecast", motion, "--lead-instants", "5"]
    cli += ["--history-instants", "10", "--move-gains-on", "present", "--out", str(tmp_path / "y")]
    done = subprocess.run(cli, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "--move-gains-on present" in done.stderr
    # and a policy.json edited to say so is refused on load, naming the field
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("policy.json", "weights.safetensors"):
        (bad / name).write_bytes((Path(motion) / name).read_bytes())
    doc = json.loads((bad / "policy.json").read_text())
    doc["ue_forecast"] = {"kind": CV, "lead_instants": 5, "history_instants": 10}
    doc["ue_forecast"]["move_gains_on"] = "present"
    (bad / "policy.json").write_text(json.dumps(doc))
    with pytest.raises(BundleError, match=r"bad/policy.json: field ue_forecast.move_gains_on"):
        load_bundle(bad)


def test_the_guard_on_the_present_apart_from_the_network_on_the_forecast(tmp_path: Path) -> None:
    """`guard_on = "present"` with the gains inputs on the forecast: the network reads what the
    all-forecast bundle reads, and the guard allows what the unforecast guard allows."""
    split = forecast_bundle(GUARD, tmp_path / "split", 20, 30, guard_on="present")
    bundle = load_bundle(split)
    assert bundle.ue_forecast == UEForecast(20, 30, "forecast", "present")
    assert json.loads((split / "policy.json").read_text())["ue_forecast"]["guard_on"] == "present"
    forecast_bundle(GUARD, tmp_path / "both", 20, 30)
    planners, walk, uav = _side_by_side((split, tmp_path / "both", GUARD), 60)
    apart = 0
    for t in range(60):
        obs_split, obs_both, obs_plain = (p.observation(uav, walk[t], t) for p in planners)
        np.testing.assert_array_equal(obs_split, obs_both)
        moves = planners[0].plan(walk[t], uav, t)
        expect = bundle.action_filter.choose_by_gains(bundle.q_values(obs_split), obs_plain[:, -5:])
        np.testing.assert_array_equal(planners[0].chosen_actions(), expect)
        apart += int(not np.array_equal(expect, bundle.act(obs_split)))
        uav = moves
    assert apart > 0  # the two guards disagree somewhere once the forecast applies
    # a guard apart needs a guard, and a round trip keeps it apart
    with pytest.raises(BundleError, match="no action_filter"):
        forecast_bundle("policies/dqn-gain-ens", tmp_path / "x", 5, 10, guard_on="present")
    assert UEForecast.from_json(bundle.ue_forecast.to_json()) == bundle.ue_forecast
    same = UEForecast(5, 10, "present", "present")
    assert "guard_on" not in same.to_json() and UEForecast.from_json(same.to_json()) == UEForecast(
        5, 10, "present"
    )
    assert same.guard_gains_on == "present"
