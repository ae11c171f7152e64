"""Scenario loading: shipped files load; every validation error names file, field and value."""

import copy
import tomllib
from pathlib import Path

import pytest

from uavctl.scenario import ScenarioError, describe_schema, load_scenario, parse_scenario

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
    (["seeds", "walk"], -1, "seeds.walk = -1: must be ≥ 0"),
    (["time", "instants"], 2.5, "time.instants = 2.5: must be an integer"),
    (["area", "height_m"], float("inf"), "area.height_m = inf: must be finite"),
    (["gbs"], {"x_m": 1.0}, "gbs = {'x_m': 1.0}: must be an array of tables ([[gbs]])"),
    (["ues", "groups", 0, "legs"], [], "ues.groups[0].legs = []: must be a non-empty array"),
    (["ues", "groups"], [], "ues.groups = []: must be a non-empty array of tables ([[ues"),
    (["uavs", "launch_xy_m"], [[700.0], [1.0, 1.0]], "uavs.launch_xy_m[0] = [700.0]: must be"),
    (["channel", "ground"], "moon", "channel.ground = 'moon': unknown ground path-loss preset"),
    (["channel", "a2g_custom"], 3, "channel.a2g_custom = 3: must be a table"),
    (["ues", "groups", 0, "legs", 1, "until"], 0.4, "legs[1].until = 0.4: must increase"),
    (["ues", "groups", 0, "start"], [0, 0, 1, 1, 1], "ues.groups[0].start = [0, 0, 1, 1, 1]"),
    (["name"], "  ", "name = '  ': must not be empty"),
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


# --- the content hash is of the validated, normalised content ----------------------------------


def _hash_of(tree: dict) -> str:
    return parse_scenario(tree, source="scen.toml").content_hash


def test_hash_is_of_normalised_numbers():
    """`1500` and `1500.0` (a float field written as an integer) are the same content."""
    as_int = copy.deepcopy(BASE)
    as_int["area"]["width_m"] = 1500
    as_int["uavs"]["launch_xy_m"] = [[700, 700], [800, 700.0]]
    as_int["ues"]["groups"][0]["legs"][0]["target"] = [0, 0, 500, 500]
    assert _hash_of(as_int) == _hash_of(BASE)
    as_int["area"]["width_m"] = 1501
    assert _hash_of(as_int) != _hash_of(BASE)


def test_hash_is_the_same_with_defaults_spelled_out_or_left_out():
    spelled = copy.deepcopy(BASE)
    spelled["description"] = BASE["description"]
    spelled["channel"].update(
        carrier_hz=2e9, spectrum="shared", bandwidth_hz=1e6, noise_dbm_per_hz=-174,
        ground_eta_db=30, ground_alpha=4,  # the "paper" ground preset's values
    )  # fmt: skip
    spelled["gbs"][0]["tx_dbm"] = 40
    spelled["uavs"]["tx_dbm"] = 37.0
    spelled["ues"]["groups"][1].update(
        start="area", drift_probability=0.9, legs=[{"until": 1, "target": "free"}]
    )
    assert _hash_of(spelled) == _hash_of(BASE)
    left_out = copy.deepcopy(BASE)
    del left_out["planning"]  # grid_size defaults to 10
    del left_out["uavs"]["altitude_band_m"]  # defaults to [0.5, 1.5] × altitude: [100, 300]
    del left_out["channel"]["pl_max_db"]
    ten = copy.deepcopy(BASE)
    ten["planning"]["grid_size"] = 10
    assert _hash_of(left_out) == _hash_of(ten)
    # and a default that is *not* the value written changes it
    spelled["channel"]["ground_alpha"] = 3.5
    assert _hash_of(spelled) != _hash_of(BASE)


def test_default_ue_group_equals_the_written_out_one():
    one = copy.deepcopy(BASE)
    del one["ues"]["groups"]
    written = copy.deepcopy(one)
    written["ues"]["groups"] = [{"name": "all", "share": 1.0}]
    a = parse_scenario(one, source="scen.toml")
    assert a.content_hash == _hash_of(written)
    assert [(g.name, g.count, g.drift_probability) for g in a.ue_groups] == [("all", 60, 0.9)]


def test_normalised_content_is_a_fixed_point_and_carries_every_default():
    s = load_scenario("scenarios/small.toml")
    content = s.content
    assert content["planning"] == {"grid_size": 6}
    assert content["channel"]["carrier_hz"] == 2e9  # default filled in
    assert content["ues"]["groups"][1]["legs"] == [{"until": 1.0, "target": "free"}]
    again = parse_scenario(copy.deepcopy(content), source="again")
    assert again.content == content and again.content_hash == s.content_hash


def test_an_unread_table_does_not_change_the_hash():
    custom = copy.deepcopy(BASE)
    custom["channel"]["a2g_custom"] = {"a": 1.0, "b": 0.1, "eta_los_db": 1.0, "eta_nlos_db": 2.0}
    assert _hash_of(custom) == _hash_of(BASE)  # a2g = "paper": the custom values are not used
    custom["channel"]["a2g"] = "custom"
    s = parse_scenario(custom, source="scen.toml")
    assert s.radio.a2g.a == 1.0 and s.content_hash != _hash_of(BASE)
    del custom["channel"]["a2g_custom"]
    with pytest.raises(ScenarioError, match=r"channel\.a2g_custom: missing required table"):
        parse_scenario(custom, source="scen.toml")


def test_allowed_keys_in_errors_come_from_the_schema():
    with pytest.raises(ScenarioError) as info:
        parse_scenario(mutate(["uavs", "colour"], "red"), source="scen.toml")
    for key in ("altitude_band_m", "altitude_m", "count", "launch_xy_m", "speed_m_s", "tx_dbm"):
        assert key in str(info.value)
    assert str(info.value).startswith("scen.toml: uavs.colour: unknown key")


def test_schema_description_lists_every_field_the_parser_accepts():
    rows = {path: (kind, default) for path, kind, default, _ in describe_schema()}
    assert rows["area.width_m"] == ("float", "required")
    assert rows["planning.grid_size"] == ("int", "10")
    assert rows["channel.ground_alpha"][1] == "derived"
    assert "ues.groups[*].legs[*].until" in rows and "gbs[*].tx_dbm" in rows
    # every leaf of the shipped paper scenario is a described field
    tree = tomllib.loads(Path("scenarios/paper.toml").read_text())

    def leaves(node, prefix=""):
        for k, v in node.items():
            if isinstance(v, dict):
                yield from leaves(v, f"{prefix}{k}.")
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                for x in v:
                    yield from leaves(x, f"{prefix}{k}[*].")
            else:
                yield f"{prefix}{k}"

    assert set(leaves(tree)) <= set(rows)
