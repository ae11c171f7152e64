"""The planner registry, the decide/assign interface and the library-backed K-means baseline."""

from __future__ import annotations

import itertools
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from uavctl.cli import main
from uavctl.planners import (
    PerInstantPlanner,
    Planner,
    PlannerSpecError,
    PolicyPlanner,
    assign_min_travel,
    lookup,
    make_planner,
    planner_label,
    planning_context,
    registered,
)
from uavctl.planners.simple import kmeans
from uavctl.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
SMALL = str(REPO / "scenarios" / "small.toml")
PLANNER_COMMANDS = ["eval", "run", "demo", "replay"]


@pytest.fixture(scope="module")
def small():
    scenario = load_scenario(SMALL)
    return scenario, planning_context(scenario)


def test_registry_has_the_baselines_and_their_shapes() -> None:
    entries = registered()
    for name in ("off", "fixed", "kmeans", "exhaustive", "local", "dqn"):
        assert name in entries, name
    assert lookup("kmeans").per_instant and lookup("exhaustive:torch").per_instant
    assert lookup("local").per_instant
    assert not lookup("fixed").per_instant and not lookup("dqn:x").per_instant
    assert lookup("dqn:x").learns and not lookup("kmeans").learns
    assert not lookup("off").transmits and lookup("kmeans").transmits


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("magic", "unknown planner 'magic'; known: "),
        ("dqn", "needs an argument: dqn:NAME|DIR"),
        ("fixed:3", "takes no argument"),
        ("exhaustive:gpu", "BACKEND must be one of auto, numba, numpy, scorer, torch"),
    ],
)
def test_bad_specs_name_spec_and_choices(spec: str, message: str) -> None:
    with pytest.raises(PlannerSpecError, match=re.escape(message)):
        lookup(spec)


@pytest.mark.parametrize("spec", ["local", "exhaustive:numpy", "kmeans", "fixed", "off"])
def test_every_command_builds_the_same_planners(small, spec: str) -> None:
    scenario, context = small
    planner = make_planner(spec, context, scenario)
    assert isinstance(planner, lookup(spec).cls)


def test_kmeans_inits_argument(small) -> None:
    scenario, context = small
    assert make_planner("kmeans", context, scenario).restarts == 8
    assert make_planner("kmeans:3", context, scenario).restarts == 3
    for bad in ("kmeans:0", "kmeans:x"):
        with pytest.raises(ValueError, match="INITS must be an integer"):
            make_planner(bad, context, scenario)


def test_exhaustive_backend_argument_reaches_the_planner(small) -> None:
    scenario, context = small
    assert make_planner("exhaustive:numpy", context, scenario).backend == "numpy"
    assert make_planner("exhaustive", context, scenario).backend == "auto"


def test_labels() -> None:
    assert planner_label("dqn:policies/paper-dqn/") == "dqn:paper-dqn"
    assert planner_label("exhaustive:torch") == "exhaustive:torch"
    assert planner_label("kmeans") == "kmeans"


@pytest.mark.parametrize("command", PLANNER_COMMANDS)
def test_help_lists_every_registered_planner(command: str, capsys) -> None:
    with pytest.raises(SystemExit):
        main([command, "--help"])
    out = capsys.readouterr().out
    listing = out[out.index("planners (--planner SPEC):") :]
    for entry in registered().values():
        line = next((ln for ln in listing.splitlines() if ln.split()[:1] == [entry.usage]), None)
        assert line is not None, f"{command} --help lacks {entry.usage}"
        assert entry.summary in line


def test_per_instant_plan_is_assign_of_decide(small) -> None:
    scenario, context = small
    planner = make_planner("kmeans", context, scenario)
    assert isinstance(planner, PerInstantPlanner)
    ue = scenario.ue_trajectory(3, 7)
    uav = np.random.default_rng(3).uniform(0, scenario.width_m, (scenario.n_uavs, 2))
    targets = planner.decide(ue[2], 2)
    planned = planner.plan(ue[2], uav, 2)
    np.testing.assert_array_equal(planned, planner.assign(targets, uav))
    # decide depends on the UEs and the instant only: same result again, anywhere
    again = make_planner("kmeans", context, scenario).decide(ue[2], 2)
    np.testing.assert_array_equal(again, targets)
    assert {tuple(p) for p in planned} == {tuple(p) for p in targets}


def test_assignment_is_min_travel_against_brute_force() -> None:
    rng = np.random.default_rng(11)
    for n in (1, 2, 5, 7):
        for _ in range(5):
            cur, tgt = rng.uniform(0, 1000, (n, 2)), rng.uniform(0, 1000, (n, 2))
            perm = assign_min_travel(cur, tgt)
            cost = np.linalg.norm(cur[:, None] - tgt[None], axis=2)
            best = min(
                sum(cost[j, p[j]] for j in range(n)) for p in itertools.permutations(range(n))
            )
            assert sorted(perm.tolist()) == list(range(n))
            assert cost[np.arange(n), perm].sum() == pytest.approx(best, rel=1e-12)
    with pytest.raises(ValueError, match="3 UAVs but 2 targets"):
        assign_min_travel(np.zeros((3, 2)), np.zeros((2, 2)))


def test_kmeans_finds_separated_clusters_and_is_seeded() -> None:
    rng = np.random.default_rng(5)
    truth = np.array([[100.0, 100.0], [900.0, 150.0], [500.0, 800.0], [150.0, 700.0]])
    pts = np.concatenate([c + rng.normal(0, 20, (200, 2)) for c in truth])
    centres = kmeans(pts, 4, random_state=3)
    # every true centre has one found centre within a few metres
    nearest = np.linalg.norm(truth[:, None] - centres[None], axis=2).min(axis=1)
    assert np.all(nearest < 5.0)
    np.testing.assert_array_equal(centres, kmeans(pts, 4, random_state=3))
    with pytest.raises(ValueError, match="at least one point"):
        kmeans(np.zeros((0, 2)), 2, 0)
    np.testing.assert_array_equal(kmeans(truth[:2], 3, 0), truth[[0, 1, 0]])


def test_dqn_planner_exposes_what_the_learner_needs() -> None:
    # the shipped scenario and bundle, anchored to the checkout (not the working folder)
    paper = load_scenario(REPO / "scenarios/paper.toml")
    planner = make_planner(f"dqn:{REPO / 'policies/paper-dqn'}", planning_context(paper), paper)
    assert isinstance(planner, PolicyPlanner) and planner.chosen_actions() is None
    ue = paper.ue_trajectory(1)[0]
    uav = np.array([[200.0, 200.0], [800.0, 200.0], [200.0, 800.0], [800.0, 800.0]])
    planned = planner.plan(ue, uav, 0)
    actions = planner.chosen_actions()
    assert actions is not None and actions.shape == (4,)
    obs = planner.observation(uav, ue, 0)
    np.testing.assert_array_equal(planner.policy_bundle().act(obs), actions)
    assert planned.shape == uav.shape
    # MOVES (uavctl.netmodel.mobility): 0 left (-x), 1 right (+x), 2 forward (+y), 3 backward
    # (-y), 4 stay; one step is the scenario's 50 m, the result clamped to the 5000 m square
    assert paper.uav_step_m == 50.0 and (paper.width_m, paper.height_m) == (5000.0, 5000.0)
    stay = planner.apply_actions(uav, np.full(4, 4))
    np.testing.assert_array_equal(planner.chosen_actions(), np.full(4, 4))
    np.testing.assert_array_equal(stay, uav)
    moves = np.array([0, 1, 2, 3])
    moved = planner.apply_actions(uav, moves)
    np.testing.assert_array_equal(planner.chosen_actions(), moves)
    np.testing.assert_array_equal(
        moved, [[150.0, 200.0], [850.0, 200.0], [200.0, 850.0], [800.0, 750.0]]
    )
    edge = np.array([[20.0, 300.0], [4980.0, 300.0], [300.0, 4980.0], [300.0, 20.0]])
    np.testing.assert_array_equal(  # each one pushed past its edge: clamped onto it
        planner.apply_actions(edge, moves),
        [[0.0, 300.0], [5000.0, 300.0], [300.0, 5000.0], [300.0, 0.0]],
    )
    zeroed = [(np.zeros_like(w), np.zeros_like(b)) for w, b in planner.policy_bundle().weights]
    planner.set_weights(zeroed)
    assert np.all(planner.policy_bundle().q_values(obs) == 0)


def test_a_new_planner_module_registers_itself(tmp_path: Path) -> None:
    """One file beside the others, nothing else edited: the registry, specs and --help see it."""
    package = tmp_path / "uavctl" / "planners"
    package.mkdir(parents=True)
    (package / "spiral.py").write_text(
        textwrap.dedent(
            """
            import numpy as np
            from uavctl.planners.base import PerInstantPlanner
            from uavctl.planners.registry import register_planner

            @register_planner("centre", "every UAV over the UE centroid (a test planner)")
            class CentrePlanner(PerInstantPlanner):
                def decide(self, ue_xy_m, instant):
                    return np.repeat(ue_xy_m.mean(axis=0)[None], self.context.n_uavs, axis=0)
            """
        )
    )
    code = textwrap.dedent(
        f"""
        import uavctl.planners as p
        p.__path__.append({str(package)!r})  # a file dropped into the package folder
        from uavctl.planners import lookup, make_planner, planning_context, planner_help
        from uavctl.scenario import load_scenario
        s = load_scenario({SMALL!r})
        planner = make_planner("centre", planning_context(s), s)
        assert lookup("centre").per_instant
        assert "every UAV over the UE centroid" in planner_help()
        print(planner.plan(s.ue_trajectory(1)[0], s.ue_trajectory(1)[0][: s.n_uavs], 0).shape)
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=False,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().startswith("(")


def test_off_planner_declares_it_does_not_transmit(small) -> None:
    scenario, context = small
    off: Planner = make_planner("off", context, scenario)
    assert off.transmits is False
    assert make_planner("fixed", context, scenario).transmits is True
