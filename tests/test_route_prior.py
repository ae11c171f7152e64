"""A bundle's route prior (`uavctl.policy.route_prior`, `uavctl bundle route-prior`): a planned
route flown where its move is within a margin of the best gain, while the crowd keeps to the
schedule the route was planned for, and never again once it leaves it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from uavctl.netmodel.mobility import MOVES, STAY
from uavctl.planners import make_planner, planning_context
from uavctl.planners.dqn import DQNPlanner
from uavctl.planners.planned_route import PlannedRoutePlanner
from uavctl.planners.route_oracle import RouteSolution
from uavctl.policy import load_bundle
from uavctl.policy.bundle import BundleError, PolicyBundle
from uavctl.policy.route_prior import (
    ROUTE_FILE,
    RoutePrior,
    RoutePriorError,
    check_margin_phases,
    check_off_route_margin,
    crowd_schedule,
    parse_margin_phases,
    quarter_shares,
)
from uavctl.scenario import load_scenario
from uavctl.train.evaluate import run_trace
from uavctl.train.export import _derived_metadata, route_prior_bundle
from uavctl.variants import load_variant

ROOT = Path(__file__).resolve().parent.parent
COUNTS = ROOT / "policies" / "dqn-gain-lead-counts"
SHIPPED = ROOT / "policies" / "dqn-gain-lead-route"
AREA = (100.0, 100.0)


def _move(name: str) -> int:
    step = {"west": [-1, 0], "east": [1, 0], "north": [0, 1], "south": [0, -1]}[name]
    return int(np.flatnonzero((np.array(step) == MOVES).all(axis=1))[0])


def test_quarter_shares_count_each_quarter_of_the_area() -> None:
    ue = np.array([[10.0, 10.0], [10.0, 90.0], [90.0, 10.0], [90.0, 90.0], [20.0, 20.0]])
    np.testing.assert_allclose(quarter_shares(ue, AREA), [0.4, 0.2, 0.2, 0.2])
    # the far edges belong to the last quarter
    np.testing.assert_allclose(quarter_shares(np.array([[100.0, 100.0]]), AREA), [0, 0, 0, 1])
    walks = [np.array([ue[:1], ue[3:4]]), np.array([ue[1:2], ue[3:4]])]
    np.testing.assert_allclose(crowd_schedule(walks, AREA), [[0.5, 0.5, 0, 0], [0, 0, 0, 1]])


def _prior(max_loss_pct: float = 1.0, distance: float = 0.3) -> RoutePrior:
    """Two UAVs on a 4-instant route; a schedule with every UE in the west-south quarter."""
    route = np.array([[[10.0, 10.0], [50.0, 50.0]]] * 4)
    route[1:, 0] = [30.0, 10.0]  # UAV 0 goes 20 m east; UAV 1 holds
    shares = np.tile([1.0, 0.0, 0.0, 0.0], (4, 1))
    return RoutePrior(route, shares, max_loss_pct, distance)


def test_the_follower_flies_the_route_within_the_margin_and_stays_off_once_off() -> None:
    follower = _prior(max_loss_pct=1.0).follower(AREA, step_m=10.0)
    uav = np.array([[10.0, 10.0], [52.0, 40.0]])
    crowd = np.array([[5.0, 5.0], [20.0, 30.0]])  # all west-south: on the schedule
    follower.observe(uav, crowd, 1)
    assert follower.on
    own = np.array([STAY, STAY])
    gains = np.zeros((2, 5), np.float32)
    # UAV 0's route move (east) is within 1 point (0.1) of its best; UAV 1's (north, 10 m
    # short) is 0.2 below its best, so UAV 1 keeps its own move
    gains[0, _move("east")], gains[0, _move("west")] = 0.0, 0.05
    gains[1, _move("south")] = 0.2
    chosen = follower.choose(own, gains)
    assert chosen.tolist() == [_move("east"), STAY] and follower.routed_moves == 1
    # within half a step of the route: stay
    follower.observe(np.array([[30.0, 14.0], [50.0, 50.0]]), crowd, 2)
    assert follower.choose(np.array([0, 0]), np.zeros((2, 5), np.float32)).tolist() == [4, 4]
    # the crowd leaves the schedule (half of it east): off, and off for good
    follower.observe(uav, np.array([[90.0, 5.0], [20.0, 30.0]]), 3)
    assert not follower.on and follower.off_schedule_at == 3
    follower.observe(uav, crowd, 3)
    assert not follower.on
    assert follower.choose(own, gains).tolist() == own.tolist()
    follower.reset()  # a new run: on the schedule again
    follower.observe(uav, crowd, 0)
    assert follower.on and follower.routed_moves == 0
    # past the route's last instant: off
    follower.observe(uav, crowd, 4)
    assert not follower.on and follower.off_schedule_at == 4


def test_a_later_margin_holds_from_its_instant_on() -> None:
    """`max_loss_pct_from`: 1 point at instants 0-1, 3 points from instant 2 on."""
    prior = dataclasses.replace(_prior(max_loss_pct=1.0), max_loss_pct_from=((2, 3.0),))
    np.testing.assert_allclose(prior.margins(), [0.1, 0.1, 0.3, 0.3], rtol=1e-6)
    assert prior.to_json()["max_loss_pct_from"] == [[2, 3.0]]
    assert "max_loss_pct_from" not in _prior().to_json()  # one margin throughout: absent
    follower = prior.follower(AREA, step_m=10.0)
    uav = np.array([[10.0, 10.0], [50.0, 50.0]])
    crowd = np.array([[5.0, 5.0]])
    gains = np.zeros((2, 5), np.float32)
    gains[0, _move("west")] = 0.2  # UAV 0's route move (east) is 2 points below its best
    own = np.array([_move("west"), STAY])
    for instant, flown in ((1, _move("west")), (2, _move("east")), (3, _move("east"))):
        follower.observe(uav, crowd, instant)
        assert follower.choose(own, gains)[0] == flown, instant


@pytest.mark.parametrize(
    ("phases", "message"),
    [
        ([[2, 0.0]], r"max_loss_pct_from\[0\] = \[2, 0.0\]: the pct"),
        ([[4, 2.0]], "past the route's 4 instants"),
        ([[2, 2.0], [2, 3.0]], "must rise"),
        ([[-1, 2.0]], "integer >= 0"),
        ([[1.5, 2.0]], "integer >= 0"),
        ([2, 2.0], r"max_loss_pct_from\[0\] = 2: must be \[instant, pct\]"),
        ("400:2", "must be a list"),
    ],
)
def test_a_malformed_later_margin_is_refused_naming_the_entry(phases: object, message: str) -> None:
    with pytest.raises(RoutePriorError, match=message):
        check_margin_phases(phases, 4)
    if isinstance(phases, list) and all(isinstance(p, list) for p in phases):
        with pytest.raises(RoutePriorError, match=message):
            dataclasses.replace(_prior(), max_loss_pct_from=tuple(map(tuple, phases)))


def test_the_margin_phases_parse_from_the_command_line() -> None:
    assert parse_margin_phases(["400:2", "450:3.5"]) == ((400, 2.0), (450, 3.5))
    for bad in ("400", "a:2", "400:x"):
        with pytest.raises(ValueError, match=f"--max-loss-pct-from '{bad}'"):
            parse_margin_phases([bad])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"max_loss_pct": 0.0}, "max_loss_pct = 0.0"),
        ({"max_loss_pct": True}, "max_loss_pct = True"),
        ({"max_schedule_distance": 1.5}, "max_schedule_distance = 1.5"),
        ({"schedule_shares": np.zeros((3, 4))}, "schedule_shares has shape"),
        ({"route_xy_m": np.zeros((4, 2))}, "route_xy_m has shape"),
    ],
)
def test_a_malformed_prior_is_refused_naming_the_field(change: dict, message: str) -> None:
    fields = dict(dataclasses.asdict(_prior()))
    fields.update(change)
    with pytest.raises(RoutePriorError, match=message):
        RoutePrior(**fields)


@pytest.fixture(scope="module")
def route_bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`uavctl bundle route-prior`'s export on the counts bundle, its route a hand-made one (the
    oracle's T = 500 plan takes minutes; the shipped bundle carries a real one)."""
    out = tmp_path_factory.mktemp("route") / "bundle"
    start = load_bundle(COUNTS).initial_uav_xy_m
    assert start is not None
    route = np.repeat(start[None], 500, axis=0)
    route[100:, 0, 0] -= 500.0  # UAV 0 moves 500 m west from instant 100
    solution = RouteSolution(route, 1.0, 1.0, "test", 1, 0.0)
    mp = pytest.MonkeyPatch()
    mp.setattr(PlannedRoutePlanner, "plan_route", lambda self, initial: solution)
    try:
        route_prior_bundle(COUNTS, out, (101,), 1.0, 0.12, ["test"])
    finally:
        mp.undo()
    return out


def test_the_export_stores_the_route_and_the_schedule(route_bundle: Path) -> None:
    bundle = load_bundle(route_bundle)
    prior = bundle.route_prior
    assert prior is not None and prior.instants == 500 and prior.n_uavs == 4
    assert prior.route_xy_m[150, 0, 0] == bundle.initial_uav_xy_m[0, 0] - 500.0  # type: ignore[index]
    sc = load_scenario("scenarios/paper.toml")
    np.testing.assert_allclose(
        prior.schedule_shares, crowd_schedule([sc.ue_trajectory(500, 101)], (5000.0, 5000.0))
    )
    doc = json.loads((route_bundle / "policy.json").read_text())
    assert doc["route_prior"]["planned_on"]["walks"] == [101]
    assert doc["results"] == {}  # measured afresh, never copied from the source
    assert doc["derived_from"]["path"] == str(COUNTS)
    assert ROUTE_FILE in doc["files"]


def _rewrite(src: Path, dst: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    doc = json.loads((dst / "policy.json").read_text())
    edit(doc, dst)
    (dst / "policy.json").write_text(json.dumps(doc))
    return dst


def test_a_bundle_with_a_bad_route_prior_is_refused_on_load(
    route_bundle: Path, tmp_path: Path
) -> None:
    def corrupt(doc: dict, root: Path) -> None:
        (root / ROUTE_FILE).write_bytes((root / ROUTE_FILE).read_bytes()[:-8] + b"\0" * 8)

    cases = {
        "corrupt": (corrupt, "corrupt"),
        "unknown": (lambda d, r: d["route_prior"].update(speed=1), "unknown key"),
        "loss": (lambda d, r: d["route_prior"].update(max_loss_pct=-1), "max_loss_pct = -1"),
        "instants": (lambda d, r: d["route_prior"].update(instants=400), "instants = 400"),
        "unlisted": (lambda d, r: d.pop("files"), "files.route_prior.safetensors"),
        "kind": (lambda d, r: d["route_prior"].update(kind="kmeans"), "route_prior.kind"),
        "later": (
            lambda d, r: d["route_prior"].update(max_loss_pct_from=[[600, 2]]),
            r"max_loss_pct_from\[0\] = \[600, 2.0\]: the instant is past",
        ),
        "off": (
            lambda d, r: d["route_prior"].update(off_route_max_loss_pct=0),
            "off_route_max_loss_pct = 0: must be a number > 0",
        ),
        "off-unfiltered": (
            lambda d, r: (
                d["route_prior"].update(off_route_max_loss_pct=0.1),
                d.pop("action_filter"),
            ),
            "off_route_max_loss_pct = 0.1 narrows the action filter, but the bundle has no",
        ),
    }
    for name, (edit, message) in cases.items():
        bad = _rewrite(route_bundle, tmp_path / name, edit)
        with pytest.raises(BundleError, match=message) as err:
            load_bundle(bad)
        assert "policy.json" in str(err.value) or ROUTE_FILE in str(err.value), name


def test_the_export_refuses_what_it_cannot_carry(route_bundle: Path, tmp_path: Path) -> None:
    with pytest.raises(BundleError, match="own walk seed 2"):
        route_prior_bundle(COUNTS, tmp_path / "own", (2,), 1.0, 0.12)
    with pytest.raises(BundleError, match="route_prior is set already"):
        route_prior_bundle(route_bundle, tmp_path / "twice", (101,), 1.0, 0.12)
    # a bundle derived from it (guard, forecast) would lose the route file
    with pytest.raises(BundleError, match="route file is not carried"):
        _derived_metadata(load_bundle(route_bundle), route_bundle, None)
    with pytest.raises(BundleError, match="does not end with the move gains"):
        route_prior_bundle(ROOT / "policies" / "dqn-grid", tmp_path / "grid", (101,), 1.0, 0.12)


def _fly(bundle: str | Path | PolicyBundle, scenario_path: str, walk_seed: int, instants: int):  # type: ignore[no-untyped-def]
    sc = load_variant(scenario_path)
    ctx = planning_context(sc)
    if isinstance(bundle, PolicyBundle):
        planner = DQNPlanner(ctx, bundle)
    else:
        planner = make_planner(f"dqn:{bundle}", ctx, sc)
    start = load_bundle(COUNTS).initial_uav_xy_m
    walk = sc.ue_trajectory(instants, walk_seed)
    trace = run_trace(planner, sc, walk, start, walk_seed)
    return planner, trace["uav_xy_m"]


def test_the_shipped_route_bundle_flies_the_route_on_the_schedule_and_the_policy_off_it() -> None:
    """The real bundle and its real route: on a paper walk it flies route moves and stays on
    the schedule; on a crowd already off the schedule at t = 0 it flies exactly as its source."""
    planner, tracks = _fly(SHIPPED, "scenarios/paper.toml", 4, 120)
    assert isinstance(planner, DQNPlanner) and planner.route_follower is not None
    metrics = planner.extra_metrics
    assert metrics["route_off_schedule_at_instant"] == -1 and metrics["route_moves"] > 100
    _, own = _fly(COUNTS, "scenarios/paper.toml", 4, 120)
    assert not np.array_equal(tracks, own)
    steps = np.abs(np.diff(tracks, axis=0)).sum(axis=-1)
    assert steps.max() <= 50.0 + 1e-9  # one step or stay, as any dqn bundle
    # variant 10030's crowd starts elsewhere: off at instant 0, and from then on the source's
    # every move within the narrower off-route margin
    planner, tracks = _fly(SHIPPED, "variant:10030", 1, 60)
    assert planner.extra_metrics == {"route_moves": 0.0, "route_off_schedule_at_instant": 0.0}
    prior = load_bundle(SHIPPED).route_prior
    assert prior is not None and prior.off_route_max_loss_pct == 0.1
    narrowed = _narrowed(load_bundle(COUNTS), 0.1)
    _, own = _fly(narrowed, "variant:10030", 1, 60)
    np.testing.assert_array_equal(tracks, own)
    _, wide = _fly(COUNTS, "variant:10030", 1, 60)
    assert not np.array_equal(tracks, wide)  # the margin is in force: the moves differ


def _narrowed(bundle: PolicyBundle, max_loss_pct: float) -> PolicyBundle:
    """`bundle` with its action filter's margin set to `max_loss_pct` points."""
    assert bundle.action_filter is not None
    f = dataclasses.replace(bundle.action_filter, max_loss_pct=max_loss_pct)
    return dataclasses.replace(bundle, action_filter=f)


def test_the_off_route_margin_narrows_the_filter_from_the_instant_the_route_is_off() -> None:
    """On a paper walk that leaves the schedule (its UEs moved east from instant 30), the
    shipped bundle flies as itself without `off_route_max_loss_pct` until that instant, and
    as its source narrowed to the off-route margin after it."""
    sc = load_scenario("scenarios/paper.toml")
    ctx = planning_context(sc)
    shipped = load_bundle(SHIPPED)
    assert shipped.route_prior is not None
    walk = sc.ue_trajectory(90, 4).copy()
    walk[30:, :, 0] = np.minimum(walk[30:, :, 0] + 2000.0, sc.width_m)  # the crowd goes east
    start = shipped.initial_uav_xy_m
    wide = dataclasses.replace(
        shipped, route_prior=dataclasses.replace(shipped.route_prior, off_route_max_loss_pct=None)
    )
    runs = {}
    for name, bundle in {"shipped": shipped, "wide": wide}.items():
        planner = DQNPlanner(ctx, bundle)
        runs[name] = run_trace(planner, sc, walk, start, 4)["uav_xy_m"]
        assert planner.extra_metrics["route_off_schedule_at_instant"] == 30, name
    # row t: the positions after instant t's move; the same up to instant 29's
    np.testing.assert_array_equal(runs["shipped"][:30], runs["wide"][:30])
    assert not np.array_equal(runs["shipped"], runs["wide"])
    # from instant 30 on, each move is the narrowed source's from the same positions (fed the
    # same UEs from instant 0, so that its forecast has the same history)
    source = DQNPlanner(ctx, _narrowed(load_bundle(COUNTS), 0.1))
    source.reset(start)
    before = np.asarray(start, dtype=np.float64)
    for t in range(len(walk)):
        planned = source.plan(walk[t], before, t)
        if t >= 30:
            np.testing.assert_array_equal(planned, runs["shipped"][t], err_msg=str(t))
        before = runs["shipped"][t]


@pytest.mark.parametrize("value", [0, -0.1, True, "0.1", float("inf")])
def test_a_malformed_off_route_margin_is_refused_naming_the_field(value: object) -> None:
    with pytest.raises(RoutePriorError, match=r"off_route_max_loss_pct = .*must be a number > 0"):
        check_off_route_margin(value)
    with pytest.raises(RoutePriorError, match="off_route_max_loss_pct"):
        dataclasses.replace(_prior(), off_route_max_loss_pct=value)  # type: ignore[arg-type]
    assert check_off_route_margin(None) is None
    assert "off_route_max_loss_pct" not in _prior().to_json()  # absent: the filter's own


def test_the_shipped_later_margin_changes_nothing_before_its_instant() -> None:
    """The real bundle against itself without `max_loss_pct_from`: the same moves up to
    instant 400, then more of the route's moves (the wider margin) on a paper walk."""
    sc = load_scenario("scenarios/paper.toml")
    ctx = planning_context(sc)
    shipped = load_bundle(SHIPPED)
    assert shipped.route_prior is not None and shipped.route_prior.max_loss_pct_from == (
        (400, 2.0),
    )
    narrow = dataclasses.replace(
        shipped, route_prior=dataclasses.replace(shipped.route_prior, max_loss_pct_from=())
    )
    walk = sc.ue_trajectory(460, 4)
    start = shipped.initial_uav_xy_m
    wide_run, narrow_run = DQNPlanner(ctx, shipped), DQNPlanner(ctx, narrow)
    wide = run_trace(wide_run, sc, walk, start, 4)["uav_xy_m"]
    own = run_trace(narrow_run, sc, walk, start, 4)["uav_xy_m"]
    np.testing.assert_array_equal(wide[:401], own[:401])  # positions after instant 400's move
    assert wide_run.extra_metrics["route_moves"] > narrow_run.extra_metrics["route_moves"]


def test_an_evaluation_on_the_walk_the_route_was_planned_on_is_refused(tmp_path: Path) -> None:
    from uavctl.train.evaluate import compare

    sc = load_scenario("scenarios/paper.toml")
    with pytest.raises(ValueError, match=r"planned on walk\(s\) \[101\]"):
        compare(sc, [f"dqn:{SHIPPED}"], [3, 101], instants=5, cache_dir=tmp_path)
    # on another scenario (a variant) walk 101 is another walk: allowed
    variant = load_variant("variant:10030")
    out = compare(variant, [f"dqn:{SHIPPED}"], [101], instants=3, reference=False,
                  cache_dir=tmp_path)  # fmt: skip
    assert "dqn:dqn-gain-lead-route" in out["planners"]


def test_the_cli_refuses_bad_input_before_planning(tmp_path: Path) -> None:
    import subprocess
    import sys

    cli = [sys.executable, "-m", "uavctl", "bundle", "route-prior"]
    limits = ["--max-loss-pct", "1", "--max-schedule-distance", "0.12"]
    cases = {
        "own-walk": ([str(COUNTS), "--walks", "2", *limits], "own walk seed 2"),
        "walks": ([str(COUNTS), "--walks", "10x", *limits], "planned-route:10x"),
        "grid": ([str(ROOT / "policies" / "dqn-grid"), *limits], "move gains"),
        "twice": ([str(SHIPPED), *limits], "route_prior is set already"),
        "distance": (
            [str(COUNTS), "--max-loss-pct", "1", "--max-schedule-distance", "2"],
            "route_prior.max_schedule_distance = 2.0",
        ),
        "later": ([str(COUNTS), *limits, "--max-loss-pct-from", "400"], "'400': expected"),
        "falling": (
            [str(COUNTS), *limits, "--max-loss-pct-from", "400:2", "300:3"],
            "max_loss_pct_from[1] = [300, 3.0]: the instants must rise",
        ),
        "off": (
            [str(COUNTS), *limits, "--off-route-max-loss-pct", "0"],
            "route_prior.off_route_max_loss_pct = 0.0: must be a number > 0",
        ),
        "unfiltered": (
            [str(ROOT / "policies" / "dqn-gain-ens"), *limits, "--off-route-max-loss-pct", "0.1"],
            "no field action_filter for --off-route-max-loss-pct 0.1",
        ),
    }
    for name, (args, message) in cases.items():
        out = tmp_path / name
        done = subprocess.run([*cli, *args, "--out", str(out)], capture_output=True, text=True,
                              timeout=120)  # fmt: skip
        assert done.returncode == 2 and message in done.stderr, (name, done.stderr)
        assert not out.exists()


def test_the_observer_acts_as_the_planner_flies_the_shipped_default() -> None:
    """`BundleObserver.act`, the documented path for a controller of its own, gives the `dqn`
    planner's moves on the real default (forecast, history, route prior) over a paper walk;
    the stateless encoding refuses it, naming the history it lacks."""
    from uavctl.policy import BundleObserver, ObservationError, encode_observation

    sc = load_scenario("scenarios/paper.toml")
    shipped = load_bundle(SHIPPED)
    walk = sc.ue_trajectory(120, 4)
    start = shipped.initial_uav_xy_m
    tracks = run_trace(DQNPlanner(planning_context(sc), shipped), sc, walk, start, 4)["uav_xy_m"]
    observer = BundleObserver.for_scenario(shipped, sc)
    high = np.array([sc.width_m, sc.height_m])
    before = np.asarray(start, dtype=np.float64)
    for t in range(len(walk)):
        actions = observer.act(before, walk[t], t)
        after = np.clip(before + shipped.moves[actions] * shipped.step_m, 0.0, high)
        np.testing.assert_array_equal(after, tracks[t], err_msg=str(t))
        before = tracks[t]
    assert observer.route is not None and observer.route.routed_moves > 100
    with pytest.raises(ObservationError, match="pass ue_past_xy_m"):
        encode_observation(observer.spec, before, walk[-1], len(walk) - 1)
