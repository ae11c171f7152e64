"""Scenario loading: shipped files load; every validation error names file, field and value."""

import copy
import tomllib
from pathlib import Path

import pytest

from uavctl.scenario import ScenarioError, load_scenario, parse_scenario

SHIPPED = sorted(Path("scenarios").glob("*.toml"))
BASE = tomllib.loads(Path("scenarios/small.toml").read_text())


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    s = load_scenario(path)
    assert s.n_ues > 0 and s.n_uavs > 0 and len(s.launch_xy_m) == s.n_uavs
    assert len(s.content_hash) == 64


def test_at_least_three_scenarios_differ_in_kind():
    names = {p.stem for p in SHIPPED}
    assert {"paper", "stadium", "commuter"} <= names


def test_paper_scenario_values():
    s = load_scenario("scenarios/paper.toml")
    assert (s.width_m, s.height_m, s.n_uavs, s.n_ues, s.instants) == (5000, 5000, 4, 500, 500)
    assert s.gbs_xy_m.tolist() == [[2500.0, 2500.0]]
    assert (s.radio.uav_tx_dbm, s.radio.gbs_tx_dbm, s.radio.pl_max_db) == (37.0, 40.0, 103.0)
    assert s.radio.carrier_hz == 2e9 and s.uav_step_m == 50.0 and s.uav_altitude_m == 200.0


def test_hash_ignores_comments_and_changes_with_content(tmp_path):
    text = Path("scenarios/small.toml").read_text()
    (tmp_path / "a.toml").write_text("# another comment\n" + text)
    (tmp_path / "b.toml").write_text(text.replace("instants = 60", "instants = 61"))
    base = load_scenario("scenarios/small.toml").content_hash
    assert load_scenario(tmp_path / "a.toml").content_hash == base
    assert load_scenario(tmp_path / "b.toml").content_hash != base


def mutate(path: list, value):
    tree = copy.deepcopy(BASE)
    node = tree
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return tree


CASES = [
    (["bogus"], 1, "bogus: unknown key"),
    (["area", "width_m"], -5.0, "area.width_m = -5.0: must be > 0"),
    (["area", "width_m"], "wide", "area.width_m = 'wide': must be a number"),
    (["uavs", "count"], 0, "uavs.count = 0: must be ≥ 1"),
    (["uavs", "count"], 3, "uavs.launch_xy_m"),
    (["uavs", "speed_m_s"], True, "uavs.speed_m_s = True: must be a number"),
    (
        ["uavs", "launch_xy_m"],
        [[700.0, 700.0], [9000.0, 1.0]],
        "uavs.launch_xy_m[1] = [9000.0, 1.0]: outside the area",
    ),
    (["gbs", 0, "x_m"], 5000.0, "gbs[0].x_m/y_m = [5000.0, 750.0]: outside the area"),
    (["ues", "count"], -1, "ues.count = -1: must be ≥ 1"),
    (["ues", "groups", 0, "share"], 0.5, "shares must add up to 1"),
    (["ues", "groups", 0, "legs", 0, "target"], [0, 0, 5000, 10], "outside the area"),
    (["ues", "groups", 0, "legs", 0, "target"], "north", "ues.groups[0].legs[0].target = 'north'"),
    (["channel", "a2g"], "lunar", "channel.a2g = 'lunar': unknown A2G environment"),
    (["channel", "spectrum"], "mixed", "channel.spectrum = 'mixed'"),
    (["channel", "fading"], "nakagami", "channel.fading = 'nakagami'"),
    (["planning", "grid_size"], 1, "planning.grid_size = 1: a 1×1 grid cannot place 2 UAVs"),
    (["time", "instants"], 1, "time.instants = 1: must be ≥ 2"),
    (["time", "instant_s"], KeyError, "time.instant_s: missing required field"),
    (["origin", "latitude_deg"], 95.0, "origin.latitude_deg = 95.0"),
    (["uavs", "altitude_band_m"], [250.0, 300.0], "uavs.altitude_band_m = [250.0, 300.0]"),
    (["seeds"], KeyError, "seeds: missing required table"),
]


@pytest.mark.parametrize(
    ("path", "value", "message"), CASES, ids=[".".join(map(str, c[0])) for c in CASES]
)
def test_validation_errors_name_file_field_and_value(path, value, message):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(mutate(path, value), source="scen.toml")
    text = str(info.value)
    assert text.startswith("scen.toml: ")
    assert message in text


def test_file_level_errors(tmp_path):
    with pytest.raises(ScenarioError, match=r"missing\.toml: no such scenario file"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed")
    with pytest.raises(ScenarioError, match=r"bad\.toml: not valid TOML"):
        load_scenario(bad)


def test_short_name_resolves_to_shipped_file():
    assert load_scenario("paper").name == "paper"
