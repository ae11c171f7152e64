"""Short DQN training runs on scenarios/small.toml: learning, resume, export, planner, eval."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from uavctl.planners import make_planner, planning_context
from uavctl.policy import load_bundle
from uavctl.scenario import load_scenario
from uavctl.train.dqn import make_args, train
from uavctl.train.evaluate import run_trace
from uavctl.train.export import export_checkpoint
from uavctl.train.reference import initial_positions

SMALL = str(Path(__file__).resolve().parents[1] / "scenarios" / "small.toml")


class RandomPlanner:
    def __init__(self, context, seed: int) -> None:
        self.context, self.rng = context, np.random.default_rng(seed)

    def reset(self, initial):
        pass

    def plan(self, ue, uav, t):
        from uavctl.netmodel.mobility import MOVES

        step = MOVES[self.rng.integers(0, 5, len(uav))] * self.context.step_m
        return self.context.clamp_to_area(np.asarray(uav)[:, :2] + step)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("runs")
    args = make_args(
        "paper",
        scenario=SMALL,
        seed=3,
        episodes=48,
        n_envs=8,
        progress=False,
        out_dir=str(out),
        run_name="small_paper",
        eval_every_episodes=16,
        checkpoint_every_episodes=16,
        command=["uavctl", "train", "--scenario", SMALL, "--episodes", "48"],
    )
    result = train(args)
    bundle = export_checkpoint(result.checkpoint, out / "bundle", write_onnx=True)
    return {"result": result, "bundle": bundle, "out": out, "args": args}


def test_training_beats_random_policy(trained) -> None:
    sc = load_scenario(SMALL)
    ctx = planning_context(sc)
    init = initial_positions(sc)
    seeds = [1, 2]
    learned, rand = [], []
    for seed in seeds:
        traj = sc.ue_trajectory(None, seed)
        planner = make_planner(f"dqn:{trained['bundle']}", ctx, sc)
        learned.append(run_trace(planner, sc, traj, init, seed)["sum_rate_bps"].mean())
        rand.append(
            np.mean(
                [
                    run_trace(RandomPlanner(ctx, k), sc, traj, init, seed)["sum_rate_bps"].mean()
                    for k in range(3)
                ]
            )
        )
    # measured sum rate (with fading), not the loss
    assert np.mean(learned) > 1.03 * np.mean(rand), (learned, rand)
    run_dir = trained["result"].run_dir
    assert (run_dir / "training_curve.png").stat().st_size > 1000
    names = {line.split(",")[3] for line in (run_dir / "scalars.csv").read_text().splitlines()[1:]}
    assert {"charts/episode_sum_rate_bps", "losses/td_loss", "charts/epsilon"} <= names


def test_bundle_metadata_and_planner(trained) -> None:
    bundle = load_bundle(trained["bundle"], n_uavs=2)
    meta = bundle.metadata
    sc = load_scenario(SMALL)
    assert meta["scenario"]["content_hash"] == sc.content_hash
    assert meta["training"]["buffer_size"] == 2000 and meta["training"]["preset"] == "paper"
    assert meta["command"][:2] == ["uavctl", "train"]
    assert meta["step_m"] == sc.uav_step_m and len(meta["initial_uav_xy_m"]) == 2
    assert meta["packages"]["numpy"] and (trained["bundle"] / "policy.onnx").is_file()
    # the bundle size is tiny (KBs), fit for git
    assert sum(p.stat().st_size for p in trained["bundle"].iterdir()) < 50_000
    # wrong fleet size for the scenario in use
    paper = load_scenario("scenarios/paper.toml")
    with pytest.raises(ValueError, match="n_uavs = 2"):
        make_planner(f"dqn:{trained['bundle']}", planning_context(paper), paper)


def test_resume_continues_identically(trained, tmp_path: Path) -> None:
    """16 + 16 episodes with a resume in between = 32 episodes straight, bit for bit."""
    common = dict(
        scenario=SMALL,
        seed=4,
        n_envs=8,
        progress=False,
        instants=20,
        eval_every_episodes=0,
        checkpoint_every_episodes=16,
    )
    straight = train(make_args("paper", episodes=32, out_dir=str(tmp_path / "a"), **common))
    first = train(make_args("paper", episodes=16, out_dir=str(tmp_path / "b"), **common))
    resumed = train(make_args("paper", episodes=32, resume=str(first.checkpoint), progress=False))
    a = torch.load(straight.checkpoint, weights_only=True)
    b = torch.load(resumed.checkpoint, weights_only=True)
    assert b["episode"] == 32
    for k in a["q_net"]:
        assert torch.equal(a["q_net"][k], b["q_net"][k]), k


def test_seed_reproducible(tmp_path: Path) -> None:
    common = dict(
        scenario=SMALL,
        seed=5,
        episodes=8,
        n_envs=8,
        instants=15,
        progress=False,
        eval_every_episodes=0,
    )
    r1 = train(make_args("dqn-grid", out_dir=str(tmp_path / "1"), **common))
    r2 = train(make_args("dqn-grid", out_dir=str(tmp_path / "2"), **common))
    a = torch.load(r1.checkpoint, weights_only=True)["q_net"]
    b = torch.load(r2.checkpoint, weights_only=True)["q_net"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_cli_train_and_export(tmp_path: Path) -> None:
    from uavctl.cli import main

    rc = main(
        [
            "train",
            "--preset",
            "dqn-grid",
            "--scenario",
            SMALL,
            "--episodes",
            "8",
            "--instants",
            "10",
            "--out-dir",
            str(tmp_path),
            "--run-name",
            "r",
            "--no-progress",
            "--device",
            "cpu",
            "--hidden-sizes",
            "16",
            "16",
        ]
    )
    assert rc == 0
    ckpt = tmp_path / "r" / "checkpoint.pt"
    rc = main(["export", str(ckpt), "--out", str(tmp_path / "pol"), "--format", "onnx"])
    assert rc == 0
    doc = json.loads((tmp_path / "pol" / "policy.json").read_text())
    assert doc["training"]["hidden_sizes"] == [16, 16] and doc["observation"]["encoding"] == "grid"
    assert doc["export_command"][:2] == ["uavctl", "export"]


def test_eval_accepts_dqn_planner(trained, tmp_path: Path) -> None:
    import uavctl.planners.exhaustive  # noqa: F401  # eval computes t = 0 with it
    from uavctl.cli import main

    rc = main(
        [
            "eval",
            "--scenario",
            SMALL,
            "--planner",
            "fixed",
            "--planner",
            f"dqn:{trained['bundle']}",
            "--instants",
            "10",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    assert rc == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert "dqn:bundle" in summary["planners"]


def test_validation_selects_exported_weights_and_n_step(tmp_path: Path) -> None:
    """With validation seeds the checkpoint keeps the best-validated weights; export takes them."""
    args = make_args(
        "dqn-grid",
        scenario=SMALL,
        seed=6,
        episodes=24,
        n_envs=8,
        instants=15,
        progress=False,
        out_dir=str(tmp_path),
        run_name="v",
        encoding_version=2,
        patch_cells=3,
        n_step=3,
        hidden_sizes=(16, 16),
        validation_seeds=(101, 102),
        eval_every_episodes=8,
    )
    result = train(args)
    ckpt = torch.load(result.checkpoint, weights_only=True)
    assert ckpt["best_episode"] in (8, 16, 24)
    assert ckpt["validation_seeds"].tolist() == [101, 102]
    out = export_checkpoint(result.checkpoint, tmp_path / "b")
    doc = json.loads((out / "policy.json").read_text())
    exported = doc["training_progress"]["exported"]
    assert exported["weights"] == "best on validation"
    assert exported["episode"] == ckpt["best_episode"]
    assert doc["observation"]["version"] == 2 and doc["training"]["n_step"] == 3
    bundle = load_bundle(out)
    np.testing.assert_array_equal(bundle.weights[0][0], ckpt["best_q_net"]["w0"].numpy())
    last = export_checkpoint(result.checkpoint, tmp_path / "last", which="last")
    assert load_bundle(last).metadata["training_progress"]["exported"]["weights"] == "last"


def test_exhaustive_tracking_moves_one_step_towards_the_optimum() -> None:
    from uavctl.planners.exhaustive import ExhaustivePlanner
    from uavctl.train.reference import ExhaustiveTrackingPlanner

    sc = load_scenario(SMALL)
    context = planning_context(sc)
    ue = sc.ue_trajectory(instants=2)[0]
    start = context.grid_candidates_xy_m()[: sc.n_uavs]  # grid points: targets are reachable
    target = ExhaustivePlanner(context).plan(ue, start, 0)
    planner = ExhaustiveTrackingPlanner(context, stride=1000)
    planner.reset(start)
    pos = start
    for t in range(60):
        new = planner.plan(ue, pos, t)
        assert np.all(np.abs(new - pos).sum(axis=1) <= context.step_m + 1e-9)  # one move each
        pos = new
    # the UAVs end on the optimal set (in some order)
    got = sorted(map(tuple, np.round(pos, 6)))
    assert got == sorted(map(tuple, np.round(target, 6)))


def test_exported_bundle_carries_its_training_curve(trained) -> None:
    import hashlib
    import json

    bundle = Path(trained["bundle"])
    curve = bundle / "training_scalars.csv"
    run_curve = Path(trained["result"].checkpoint).parent / "scalars.csv"
    assert curve.read_bytes() == run_curve.read_bytes()
    doc = json.loads((bundle / "policy.json").read_text())
    assert (
        doc["files"]["training_scalars.csv"]["sha256"]
        == hashlib.sha256(curve.read_bytes()).hexdigest()
    )


@pytest.mark.parametrize("name", ["paper-dqn", "dqn-grid", "dqn-crowd", "dqn-motion", "dqn-gain"])
def test_shipped_bundles_carry_their_training_curve(name) -> None:
    import hashlib
    import json

    bundle = Path("policies") / name
    doc = json.loads((bundle / "policy.json").read_text())
    data = (bundle / "training_scalars.csv").read_bytes()
    assert doc["files"]["training_scalars.csv"]["sha256"] == hashlib.sha256(data).hexdigest()
    assert b"charts/episode_sum_rate_bps" in data


def test_resume_with_crowd_variants_continues_identically(tmp_path: Path) -> None:
    """The variant draw is part of the resumed state: before, a resume restarted it, so a run
    trained on variants (dqn-crowd: 256 + resume to 384) was not the straight run."""
    common = dict(
        scenario="paper", seed=2, n_envs=4, progress=False, instants=6, eval_every_episodes=0,
        checkpoint_every_episodes=4, train_variants=8, learning_starts=16, batch_size=16,
    )  # fmt: skip
    straight = train(make_args("paper", episodes=8, out_dir=str(tmp_path / "a"), **common))
    first = train(make_args("paper", episodes=4, out_dir=str(tmp_path / "b"), **common))
    resumed = train(make_args("paper", episodes=8, resume=str(first.checkpoint), progress=False))
    a = torch.load(straight.checkpoint, weights_only=True)
    b = torch.load(resumed.checkpoint, weights_only=True)
    assert b["episode"] == 8
    assert a["variant_rng_json"] == b["variant_rng_json"]
    for k in a["q_net"]:
        assert torch.equal(a["q_net"][k], b["q_net"][k]), k


def test_a_run_within_the_gain_margin_exports_a_guarded_bundle(tmp_path: Path) -> None:
    """`max_loss_pct`: the run acts within the filter (rollouts, validation) and the bundle it
    exports carries it; flown, no UAV gives up more than the margin of its best move's gain."""
    from uavctl.netmodel.mobility import MOVES
    from uavctl.policy.observation import move_gains

    args = make_args(
        "dqn-grid",
        scenario=SMALL,
        seed=6,
        episodes=8,
        n_envs=8,
        instants=10,
        progress=False,
        out_dir=str(tmp_path),
        run_name="g",
        encoding="ego",
        encoding_version=3,
        reward="rate-change",
        hidden_sizes=(16, 16),
        validation_seeds=(101,),
        eval_every_episodes=8,
        max_loss_pct=0.3,
    )
    result = train(args)
    out = export_checkpoint(result.checkpoint, tmp_path / "b")
    bundle = load_bundle(out)
    assert bundle.metadata["action_filter"] == {"kind": "gain-margin", "max_loss_pct": 0.3}
    sc = load_scenario(SMALL)
    planner = make_planner(f"dqn:{out}", planning_context(sc), sc)
    spec = bundle.observation_for(sc)
    walk = sc.ue_trajectory(10, 1)
    uav = initial_positions(sc)
    planner.reset(uav)
    for t in range(len(walk)):
        gains = move_gains(spec, uav[None], walk[t][None])[0] * 10.0
        planned = planner.plan(walk[t], uav, t)
        step = np.rint((planned - uav) / sc.uav_step_m)
        moved = [int(np.flatnonzero((s == MOVES).all(axis=1))[0]) for s in step]
        assert (gains.max(axis=1) - gains[np.arange(len(moved)), moved] <= 0.3 + 1e-6).all()
        uav = planned
    with pytest.raises(ValueError, match="move_gain"):
        train(make_args("dqn-grid", scenario=SMALL, episodes=1, instants=2, progress=False,
                        out_dir=str(tmp_path), run_name="v2", encoding="ego",
                        encoding_version=2, max_loss_pct=0.3))  # fmt: skip


def test_a_run_with_lagging_vehicles_is_seeded_and_checks_its_range(tmp_path: Path) -> None:
    """`reach_fraction_min`: the same seed gives the same weights; the episodes' UAVs stop
    short (other weights than arriving ones); a share outside (0, 1] is refused."""

    def run(name: str, reach_min: float) -> np.ndarray:
        args = make_args(
            "dqn-grid", scenario=SMALL, seed=4, episodes=8, n_envs=8, instants=12,
            progress=False, out_dir=str(tmp_path), run_name=name, hidden_sizes=(16,),
            validation_seeds=(), eval_every_episodes=0, reach_fraction_min=reach_min,
            learning_starts=16, batch_size=16,
        )  # fmt: skip
        result = train(args)
        return torch.load(result.checkpoint, weights_only=True)["q_net"]["w0"].numpy()

    first, again, arriving = run("a", 0.5), run("b", 0.5), run("c", 1.0)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, arriving)
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="reach_fraction_min"):
            run(f"bad{bad}", bad)
