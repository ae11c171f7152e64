"""Follow any crowd: the scenario-variant family and the hand-written held-out variants."""

from __future__ import annotations

import hashlib
import tomllib

import numpy as np
import pytest

from uavctl.netmodel.mobility import Rect
from uavctl.scenario import load_scenario, parse_scenario
from uavctl.variants import (
    BASE_SCENARIO,
    HELD_OUT,
    TRAIN,
    hand_written,
    load_variant,
    split,
    to_toml,
    variant,
    variant_tree,
)


def test_same_index_same_variant_and_the_paper_untouched() -> None:
    before = hashlib.sha256(BASE_SCENARIO.read_bytes()).hexdigest()
    a, b = variant(17), variant(17)
    assert a.content_hash == b.content_hash
    np.testing.assert_array_equal(a.ue_trajectory(30, 1), b.ue_trajectory(30, 1))
    assert variant(18).content_hash != a.content_hash
    assert hashlib.sha256(BASE_SCENARIO.read_bytes()).hexdigest() == before
    assert load_scenario(BASE_SCENARIO).name == "paper"


def test_splits_are_fixed_and_disjoint() -> None:
    assert set(TRAIN).isdisjoint(HELD_OUT)
    assert split("train", 3) == [0, 1, 2]
    assert split("held-out", 2) == [HELD_OUT[0], HELD_OUT[1]]
    hashes_train = {variant(i).content_hash for i in split("train", 20)}
    hashes_held = {variant(i).content_hash for i in split("held-out", 20)}
    assert not hashes_train & hashes_held
    with pytest.raises(ValueError, match="unknown split"):
        split("test")


def test_variants_keep_the_paper_setting_and_vary_the_crowd() -> None:
    paper = load_scenario(BASE_SCENARIO)
    crowds, speeds, regions = set(), set(), set()
    for i in split("train", 40):
        s = variant(i)
        assert (s.width_m, s.height_m, s.n_uavs, s.n_ues, s.instants) == (
            paper.width_m, paper.height_m, paper.n_uavs, paper.n_ues, paper.instants,
        )  # fmt: skip
        assert s.radio == paper.radio and np.array_equal(s.gbs_xy_m, paper.gbs_xy_m)
        assert s.grid_size == paper.grid_size and s.uav_step_m == paper.uav_step_m
        moving = [g for g in s.ue_groups if g.name.startswith("crowd")]
        crowds.add(len(moving))
        speeds.add(s.ue_speed_m_s)
        for g in moving:
            regions.update(leg.target for leg in g.legs if isinstance(leg.target, Rect))
    assert crowds == {1, 2, 3}
    assert len(speeds) > 10 and len(regions) > 10


def test_a_variant_writes_as_toml_and_loads_back(tmp_path) -> None:
    tree = variant_tree(HELD_OUT[3])
    text = to_toml(tree)
    assert tomllib.loads(text) == tree
    path = tmp_path / "v.toml"
    path.write_text(text)
    assert load_scenario(path).content_hash == variant(HELD_OUT[3]).content_hash
    assert load_variant(f"variant:{HELD_OUT[3]}").content_hash == variant(HELD_OUT[3]).content_hash
    with pytest.raises(ValueError, match="integer"):
        load_variant("variant:x")


def test_hand_written_variants_load_and_move_the_crowd_elsewhere() -> None:
    paper = load_scenario(BASE_SCENARIO)
    section1 = Rect(0.0, 0.0, 2500.0, 2500.0)
    variants = hand_written()
    assert len(variants) >= 3
    paper_mid = paper.ue_trajectory(251, 1)[250]
    for s in variants:
        parse_scenario(s.content, source=s.name)  # valid
        assert s.radio == paper.radio and s.n_uavs == paper.n_uavs
        mid = s.ue_trajectory(300, 1)
        # the crowd is somewhere other than the paper's: the mid-window layouts differ
        share_paper = np.mean(section1.contains(paper_mid))
        shares = [np.mean(section1.contains(mid[t])) for t in (150, 250, 299)]
        assert max(abs(x - share_paper) for x in shares) > 0.2, s.name
