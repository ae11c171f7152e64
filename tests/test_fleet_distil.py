"""Distilling the gain-margin teacher into the plain deep set (`uavctl.train.fleet_distil`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from uavctl.netmodel.reward import RATE_CHANGE_CLIP
from uavctl.policy import load_bundle
from uavctl.train.fleet_distil import DistilArgs, rollout, row_sampler, soft_targets, train


def test_soft_targets_mix_the_teachers_move_and_the_gains() -> None:
    labels = torch.tensor([0, 3])
    gains = torch.tensor([[0.1, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]])
    hard = soft_targets(labels, gains, 0.0, 0.5)
    assert torch.equal(hard, torch.nn.functional.one_hot(labels, 5).float())
    mixed = soft_targets(labels, gains, 0.5, 0.5)
    torch.testing.assert_close(mixed.sum(-1), torch.ones(2))
    # row 0: gain 1 point over the others at τ = 0.5 points: e² times each other move's weight
    soft0 = (mixed[0] - 0.5 * hard[0]) / 0.5
    torch.testing.assert_close(soft0[0] / soft0[1], torch.tensor(np.exp(2.0), dtype=torch.float32))
    # row 1: every gain equal: uniform half, the teacher's move the other half
    torch.testing.assert_close(mixed[1], torch.tensor([0.1, 0.1, 0.1, 0.6, 0.1]))
    assert RATE_CHANGE_CLIP == 10.0  # gains are stored / 10: the τ above is in points


def test_a_teacher_window_labels_every_uav_with_the_guards_own_move() -> None:
    args = DistilArgs(window_instants=3)
    run = rollout(100_001, args, None, 1)
    teacher = load_bundle(args.teacher)
    m = run["n_uavs"]
    assert run["obs"].shape == (3 * m, teacher.network.obs_dim - 5)
    assert run["labels"].shape == (3 * m,) and run["gains"].shape == (3 * m, 5)
    # the label of each row is the move that is best or within the margin of the best gain
    best = run["gains"].max(axis=1)
    chosen = run["gains"][np.arange(len(run["labels"])), run["labels"]]
    margin = teacher.action_filter.to_json()["max_loss_pct"] / RATE_CHANGE_CLIP
    assert np.all(chosen >= best - margin - 1e-6)
    again = rollout(100_001, args, None, 1)
    np.testing.assert_array_equal(run["labels"], again["labels"])  # same seed, same window


def test_a_short_run_writes_a_fleet_bundle_and_refuses_to_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = DistilArgs(
        episodes=2, rounds=1, round_episodes=1, window_instants=3, validation_episodes=1,
        gradient_steps=3, out=str(out),
    )  # fmt: skip
    path = train(args)
    bundle = load_bundle(path)
    parent = load_bundle(args.init_bundle)
    assert bundle.fleet_agnostic and bundle.action_filter is None
    assert bundle.network == parent.network
    meta = json.loads((path / "policy.json").read_text())
    assert meta["training"]["method"] == "fleet-distil"
    assert meta["results"] == {}  # measured later, on this bundle
    assert meta["trained_ranges"] == parent.metadata["trained_ranges"]
    rounds = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rounds] == ["parent", 0, 1]
    assert rounds[2]["flown_by"] == "student" and rounds[2]["rows"] > rounds[1]["rows"]
    assert (path / "rounds.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [r["round"] for r in meta["training_progress"]["rounds"]] == ["parent", 0, 1]
    with pytest.raises(FileExistsError, match="exists"):
        train(args)


def test_the_teacher_must_carry_the_gains(tmp_path: Path) -> None:
    args = DistilArgs(teacher="policies/dqn-fleet", out=str(tmp_path / "x"))
    with pytest.raises(ValueError, match="gain-margin"):
        train(args)
    assert not (tmp_path / "x").exists()


def test_window_weighting_draws_every_window_equally_whatever_its_rows() -> None:
    # a 2-UAV window (100 rows) beside a 64-UAV one (3200 rows): per row the big one takes 97 %
    sizes = [100, 3200]
    draw = row_sampler(3300, sizes, "window", 4096, np.random.default_rng(0))
    rows = np.concatenate([draw() for _ in range(10)])
    assert rows.min() >= 0 and rows.max() < 3300
    small = float(np.mean(rows < 100))
    assert 0.47 < small < 0.53
    # within the big window every row is drawn (uniform inside a window)
    assert len(np.unique(rows[rows >= 100])) > 3000
    per_row = row_sampler(3300, sizes, "row", 4096, np.random.default_rng(0))()
    assert float(np.mean(per_row < 100)) < 0.06
    with pytest.raises(ValueError, match="sum to 3299"):
        row_sampler(3300, [100, 3199], "window", 8, np.random.default_rng(0))


def test_an_unknown_row_weighting_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    args = DistilArgs(row_weighting="fleet", out=str(tmp_path / "x"))
    with pytest.raises(ValueError, match="row_weighting: 'fleet'"):
        train(args)
    assert not (tmp_path / "x").exists()


def test_variant_windows_fly_the_papers_crowd_variants(tmp_path: Path) -> None:
    from uavctl.train.fleet_distil import VARIANT_TASK_BASE

    args = DistilArgs(window_instants=2, variant_share=0.5)
    run = rollout(VARIANT_TASK_BASE + 3, args, None, 1)
    assert run["n_uavs"] == 4 and run["obs"].shape[0] == 2 * 4  # the paper fleet
    with pytest.raises(ValueError, match=r"variant_share: 1\.5"):
        train(DistilArgs(variant_share=1.5, out=str(tmp_path / "x")))
    with pytest.raises(ValueError, match="more than the 9000"):  # before any window is flown
        train(DistilArgs(variant_share=1.0, episodes=9001, out=str(tmp_path / "x")))
    assert not (tmp_path / "x").exists()


def test_paper_windows_fly_paper_toml_on_training_walks_only(tmp_path: Path, monkeypatch) -> None:
    """A paper task flies scenarios/paper.toml on the walk its index names (training walks from
    PAPER_TRAIN_WALKS on, validation 101-103), never a drawn walk that could be a reported one."""
    from uavctl.scenario import Scenario
    from uavctl.train import fleet_distil as fd

    walks: list[tuple[str, int]] = []
    real = Scenario.ue_trajectory

    def spy(self: Scenario, instants: int | None = None, walk_seed: int | None = None):
        walks.append((self.name, walk_seed))
        return real(self, instants, walk_seed)

    monkeypatch.setattr(Scenario, "ue_trajectory", spy)
    args = DistilArgs(window_instants=2, paper_share=0.5)
    run = rollout(fd.PAPER_TASK_BASE + fd.PAPER_TRAIN_WALKS + 7, args, None, 1)
    assert run["n_uavs"] == 4 and run["obs"].shape[0] == 2 * 4
    assert ("paper", fd.PAPER_TRAIN_WALKS + 7) in walks
    assert min(fd.PAPER_VALIDATION_WALKS) > 6  # walks 1-6 are the reported and tuning ones
    assert max(fd.PAPER_VALIDATION_WALKS) < fd.PAPER_TRAIN_WALKS
    with pytest.raises(ValueError, match=r"paper_share: -0\.1"):
        train(DistilArgs(paper_share=-0.1, out=str(tmp_path / "x")))
    with pytest.raises(ValueError, match=r"variant_share \+ paper_share: 1\.2"):
        train(DistilArgs(paper_share=0.6, variant_share=0.6, out=str(tmp_path / "x")))
    assert not (tmp_path / "x").exists()
