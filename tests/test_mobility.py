"""UE mobility: the paper's schedule and the random-walk rule."""

import numpy as np
import pytest

from uavctl.netmodel.mobility import (
    MOVES,
    Leg,
    RandomWalkMobility,
    Rect,
    UEGroup,
    section_one,
    share_inside,
)
from uavctl.scenario import load_scenario


@pytest.fixture(scope="module")
def paper_trajectory():
    return load_scenario("scenarios/paper.toml").ue_trajectory()


def test_paper_schedule_converges_to_section_one_and_back(paper_trajectory):
    s1 = section_one(5000.0, 5000.0)
    t = len(paper_trajectory)
    assert share_inside(paper_trajectory[0], s1) == pytest.approx(0.25, abs=0.06)
    assert share_inside(paper_trajectory[t // 2], s1) == pytest.approx(0.90, abs=0.03)
    assert share_inside(paper_trajectory[-1], s1) == pytest.approx(0.25, abs=0.06)


def test_steps_are_the_five_moves_inside_the_area(paper_trajectory):
    step = np.diff(paper_trajectory, axis=0) / 25.0
    lengths = np.abs(step).sum(axis=-1)
    assert set(np.round(np.unique(lengths), 9)) <= {0.0, 1.0}
    assert paper_trajectory.min() >= 0.0 and paper_trajectory.max() <= 5000.0


def test_free_walk_moves_uniformly():
    area = Rect(0, 0, 10_000, 10_000)
    group = UEGroup("g", 2000, Rect(4000, 4000, 6000, 6000), (Leg(1.0, "free"),))
    tr = RandomWalkMobility(area, (group,), 1.0, 50).trajectory(0, np.random.default_rng(5))
    moves = np.diff(tr, axis=0).reshape(-1, 2)
    counts = np.array([np.sum(np.all(moves == m, axis=1)) for m in MOVES])
    assert np.allclose(counts / counts.sum(), 0.2, atol=0.01)


def test_initial_positions_fixed_by_seed_walk_by_its_own_rng():
    s = load_scenario("scenarios/small.toml")
    a, b = s.ue_trajectory(walk_seed=1), s.ue_trajectory(walk_seed=2)
    assert np.array_equal(a[0], b[0])
    assert not np.array_equal(a[5], b[5])
    assert np.array_equal(a, s.ue_trajectory(walk_seed=1))


def test_reflecting_edges_keep_ues_inside():
    area = Rect(0, 0, 100, 100)
    g = UEGroup("g", 300, area, (Leg(1.0, "free"),))
    tr = RandomWalkMobility(area, (g,), 30.0, 200).trajectory(1, np.random.default_rng(1))
    assert tr.min() >= 0 and tr.max() <= 100


def test_short_horizon_is_a_prefix_of_the_full_schedule():
    s = load_scenario("scenarios/small.toml")
    full, short = s.ue_trajectory(), s.ue_trajectory(instants=20)
    assert np.array_equal(short, full[:20])
