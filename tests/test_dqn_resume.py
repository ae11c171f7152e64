"""`--resume` of the per-UAV DQN trainer: N/2 episodes resumed to N are the straight N-episode run
(weights, optimizer, replay, generators, best weights, scalars), also after a crash that logged
rows past the last checkpoint; the resuming command changes exactly the settings it gives."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import torch

from uavctl.cli import main
from uavctl.train import dqn, fleet
from uavctl.train import env as train_env
from uavctl.train.dqn import make_args, train
from uavctl.train.export import export_checkpoint

from .checkpoint_checks import assert_same as _assert_same
from .checkpoint_checks import load_checkpoint as _load
from .checkpoint_checks import scalar_rows as _scalars

SMALL = "scenarios/small.toml"
# tiny runs on scenarios/small.toml: 2 episodes a batch of 6 instants, learning from the 2nd
TINY: dict[str, Any] = dict(
    scenario=SMALL,
    seed=4,
    n_envs=2,
    instants=6,
    learning_starts=8,
    batch_size=8,
    target_update_steps=5,
    checkpoint_every_episodes=2,
    validation_seeds=(101,),
    device="cpu",
    progress=False,
)


def _assert_same_run(straight: Path, resumed: Path) -> None:
    a, b = _load(straight), _load(resumed)
    assert a["episode"] == b["episode"] == 8 and a["update_step"] > 0
    rows = _scalars(straight.parent)
    assert _scalars(resumed.parent) == rows
    assert len(rows) > 20 and any(r[2] == "charts/val_sum_rate_bps" for r in rows)
    for key in (
        "q_net", "target_net", "optimizer", "replay", "torch_generator", "update_step",
        "numpy_rng_json", "variant_rng_json", "shaping_rng_json", "global_step", "agent_steps",
        "best_q_net", "best_episode", "best_val_sum_rate_bps",
        # what a resume continues from: the state before the end-of-run validation (and
        # `scalars_bytes`, which counts the wall-clock column's digits too)
        "loop", "loop_best_q_net",
    ):  # fmt: skip
        _assert_same(a[key], b[key], key)


@pytest.mark.parametrize("eval_every", [4, 5])
def test_resume_continues_the_run_identically(tmp_path: Path, eval_every: int) -> None:
    """eval_every 4: the first run validates at 4 as the straight run does; 5: only because it
    ends there, which the straight run (6, 8) never does. A resume continues the loop, not the
    validation that ended the first run (its best weights, its scalars rows)."""
    tiny = {**TINY, "eval_every_episodes": eval_every}
    straight = train(make_args("paper", episodes=8, out_dir=str(tmp_path / "a"), **tiny))
    first = train(make_args("paper", episodes=4, out_dir=str(tmp_path / "b"), **tiny))
    assert main(["train", "--resume", str(first.checkpoint), "--episodes", "8"]) == 0
    _assert_same_run(straight.checkpoint, first.checkpoint)


def test_resume_after_a_crash_drops_the_rows_past_the_checkpoint(tmp_path: Path) -> None:
    """The crash: the checkpoint at 4 is the last one on disk, but scalars.csv has the rows of
    episodes 5-6 (a run that got that far and died before writing its next checkpoint)."""
    tiny = {**TINY, "eval_every_episodes": 3}
    straight = train(make_args("paper", episodes=8, out_dir=str(tmp_path / "a"), **tiny))
    first = train(make_args("paper", episodes=4, out_dir=str(tmp_path / "b"), **tiny))
    at_4 = tmp_path / "checkpoint-at-4.pt"
    shutil.copy(first.checkpoint, at_4)
    further = main(["train", "--resume", str(first.checkpoint), "--episodes", "6"])
    assert further == 0
    shutil.copy(at_4, first.checkpoint)  # what the crash left: the checkpoint of episode 4
    rows_6 = _scalars(first.run_dir)
    assert any(r[0] == "6" for r in rows_6)  # the crashed run's rows past the checkpoint
    assert main(["train", "--resume", str(first.checkpoint), "--episodes", "8"]) == 0
    _assert_same_run(straight.checkpoint, first.checkpoint)
    assert not (first.run_dir / "scalars.csv.tmp").exists()


def test_resume_refuses_scalars_shorter_than_the_checkpoint(tmp_path: Path, capsys) -> None:
    first = train(make_args("paper", episodes=2, out_dir=str(tmp_path), **TINY))
    csv_path = first.run_dir / "scalars.csv"
    csv_path.write_bytes(csv_path.read_bytes()[:40])
    assert main(["train", "--resume", str(first.checkpoint), "--episodes", "4"]) == 2
    err = capsys.readouterr().err
    assert f"--resume {first.checkpoint}: {csv_path} is missing or shorter" in err


# --- what the resuming command gives --------------------------------------------------------


def forbid_training(monkeypatch: pytest.MonkeyPatch, envs: bool = True) -> None:
    """Training episodes would start: fail at once (a refusal comes before them; without the
    fix, `--preset dqn-fleet` made a resume run the preset's 100 000 episodes). `envs`: no
    environment at all (the per-UAV trainer builds one before anything else; the deep-set
    trainer's end-of-run validation builds its own)."""

    def forbidden(*_a: Any, **_k: Any) -> Any:
        raise AssertionError("training started")

    if envs:
        monkeypatch.setattr(train_env, "BatchedMovementEnv", forbidden)
    real_draw = fleet.random_fleet_scenario

    def training_draws_forbidden(args: Any, index: int) -> Any:
        if index < fleet.VALIDATION_INDEX_BASE and index != 0:  # 0: the network's shape probe
            raise AssertionError("training started")
        return real_draw(args, index)

    monkeypatch.setattr(fleet, "random_fleet_scenario", training_draws_forbidden)


@pytest.fixture
def per_uav(tmp_path: Path) -> Path:
    tiny = {**TINY, "n_envs": 8, "instants": 2, "eval_every_episodes": 0}
    run = make_args("paper", episodes=8, out_dir=str(tmp_path), run_name="per_uav", **tiny)
    return train(run).checkpoint


def test_an_explicit_default_episode_target_is_honoured(per_uav: Path) -> None:
    """`--episodes 256` is the flag's default; given, it is the new target all the same."""
    assert main(["train", "--resume", str(per_uav), "--episodes", "256"]) == 0
    assert _load(per_uav)["episode"] == 256


def test_a_resume_never_lowers_the_target_nor_takes_the_default(per_uav: Path) -> None:
    assert main(["train", "--resume", str(per_uav), "--episodes", "4", "--no-progress"]) == 0
    assert _load(per_uav)["episode"] == 8
    assert main(["train", "--resume", str(per_uav), "--preset", "paper"]) == 0  # its own preset
    assert _load(per_uav)["episode"] == 8


@pytest.mark.parametrize("preset", ["dqn-fleet", "dqn-grid"])
def test_a_preset_other_than_the_checkpoints_is_refused(
    per_uav: Path, preset: str, capsys, monkeypatch
) -> None:
    forbid_training(monkeypatch)
    argv = ["train", "--preset", preset, "--resume", str(per_uav), "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"--preset {preset}" in err and f"--resume {per_uav}" in err
    assert "a per-UAV DQN checkpoint, trained with --preset paper" in err
    assert _load(per_uav)["episode"] == 8


def test_settings_a_resume_cannot_change_are_refused(per_uav: Path, capsys, monkeypatch) -> None:
    forbid_training(monkeypatch)
    argv = ["train", "--resume", str(per_uav), "--learning-rate", "0.5", "--max-wall-s", "9"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"--learning-rate with --resume {per_uav}" in err
    assert "only --episodes, --max-wall-s may be given" in err


def test_a_deep_set_resume_takes_no_preset_defaults(tmp_path: Path, capsys, monkeypatch) -> None:
    """dqn-fleet's own defaults (100 000 episodes, 1800 s) are not a resumed run's targets, from
    the command line or from a call; a per-UAV preset is refused for its checkpoint."""
    tiny = dict(
        fleet_max_uavs=3, fleet_max_ues=300, fleet_max_area_m=3000.0, fleet_instants=12,
        fleet_window_instants=4, n_envs=2, learning_starts=16, batch_size=16, buffer_size=400,
        hidden_sizes=(16,), set_hidden=8, eval_every_episodes=2, checkpoint_every_episodes=2,
        validation_seeds=(101,), max_wall_s=0.0, seed=4, progress=False,
    )  # fmt: skip
    run = train(make_args("dqn-fleet", episodes=2, out_dir=str(tmp_path), **tiny))
    forbid_training(monkeypatch, envs=False)
    argv = ["train", "--preset", "dqn-fleet", "--resume", str(run.checkpoint), "--no-progress"]
    assert main(argv) == 0
    ckpt = _load(run.checkpoint)
    assert ckpt["episode"] == 2
    assert '"max_wall_s": 0.0' in ckpt["args_json"] and '"episodes": 2,' in ckpt["args_json"]
    # a call: what differs from the preset's defaults is what it gives
    resumed = train(make_args("dqn-fleet", resume=str(run.checkpoint), progress=False))
    assert resumed.episodes == 2
    assert main(["train", "--preset", "paper", "--resume", str(run.checkpoint)]) == 2
    err = capsys.readouterr().err
    assert "--preset paper (a preset of the per-UAV DQN trainer)" in err
    assert f"--resume {run.checkpoint}: that is a deep-set checkpoint" in err


def test_an_older_checkpoint_keeps_the_rows_of_its_episodes(per_uav: Path) -> None:
    """A checkpoint written before `scalars_bytes` was recorded: the rows up to its episode are
    kept, those of later episodes (here a resume to 16 whose checkpoints were lost) dropped."""
    old = {
        k: v
        for k, v in _load(per_uav).items()
        if k not in ("scalars_bytes", "loop", "loop_best_q_net")
    }
    assert main(["train", "--resume", str(per_uav), "--episodes", "16", "--no-progress"]) == 0
    rows_16 = _scalars(per_uav.parent)
    torch.save(old, per_uav)  # the crash left the older checkpoint of episode 8
    assert main(["train", "--resume", str(per_uav), "--episodes", "16", "--no-progress"]) == 0
    assert _scalars(per_uav.parent) == rows_16 and any(r[0] == "16" for r in rows_16)


def test_a_resume_into_another_folder_is_refused(
    per_uav: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    forbid_training(monkeypatch)
    out = tmp_path / "elsewhere"
    assert main(["train", "--resume", str(per_uav), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--out {out} with --resume {per_uav}: a resume continues in the checkpoint's" in err
    assert main(["train", "--resume", str(per_uav), "--run-name", "x"]) == 2
    assert f"--run-name with --resume {per_uav}" in capsys.readouterr().err
    assert not out.exists()


# --- the wall-time budget (--max-wall-s) ------------------------------------------------------


def _clock_of_batches(monkeypatch: pytest.MonkeyPatch, batch_s: float) -> None:
    """The trainer's clock, stepped `batch_s` per training batch (each starts with one
    `env.reset`): where a budget stops the run does not hang on the machine's load."""
    now = [0.0]
    clock = SimpleNamespace(perf_counter=lambda: now[0], strftime=time.strftime)
    monkeypatch.setattr(dqn, "time", clock)
    real_reset = train_env.BatchedMovementEnv.reset

    def reset(self: Any, walk_seeds: Any) -> Any:
        now[0] += batch_s
        return real_reset(self, walk_seeds)

    monkeypatch.setattr(train_env.BatchedMovementEnv, "reset", reset)


def test_a_wall_budget_stops_the_run_and_the_bundle_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """10 s a batch of 2 episodes, a budget of 25 s: the batch that passes it (the 3rd, at 30 s)
    is the last, then the checkpoint and the end-of-run validation (6 is not a periodic one)."""
    _clock_of_batches(monkeypatch, 10.0)
    tiny = {**TINY, "eval_every_episodes": 4}
    run = train(make_args("paper", episodes=8, max_wall_s=25.0, out_dir=str(tmp_path), **tiny))
    assert (run.episodes, run.wall_s) == (6, 30.0)
    assert run.stopped_on == "max_wall_s"
    ckpt = _load(run.checkpoint)
    assert (ckpt["episode"], ckpt["stopped_on"]) == (6, "max_wall_s")
    rows = _scalars(run.run_dir)
    assert ("6", rows[-1][1], "run/stopped_on_max_wall_s", "25") in rows
    assert rows[-1][0] == "6" and rows[-1][2] == "charts/val_sum_rate_bps"  # the final validation
    bundle = export_checkpoint(run.checkpoint, tmp_path / "bundle")
    progress = json.loads((bundle / "policy.json").read_text())["training_progress"]
    assert (progress["stopped_on"], progress["episodes"]) == ("max_wall_s", 6)


def test_a_resume_continues_a_run_its_budget_stopped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The budget is the run's total: resumed with it as it is, the run has spent it (no batch,
    it ends as before); with a higher one it goes on, to the straight run's weights and rows."""
    tiny = {**TINY, "eval_every_episodes": 4}
    straight = train(make_args("paper", episodes=8, out_dir=str(tmp_path / "a"), **tiny))
    _clock_of_batches(monkeypatch, 10.0)
    first = train(make_args("paper", episodes=8, max_wall_s=25.0, out_dir=str(tmp_path / "b"),
                            **tiny))  # fmt: skip
    assert main(["train", "--resume", str(first.checkpoint)]) == 0
    assert "stopped on the wall-time budget (--max-wall-s 25)" in capsys.readouterr().out
    assert (_load(first.checkpoint)["episode"], _load(first.checkpoint)["stopped_on"]) == (
        6,
        "max_wall_s",
    )
    assert main(["train", "--resume", str(first.checkpoint), "--max-wall-s", "20"]) == 2
    err = capsys.readouterr().err
    assert f"--max-wall-s 20 with --resume {first.checkpoint}: lower than the checkpoint's " in err
    assert "--max-wall-s 25;" in err
    assert main(["train", "--resume", str(first.checkpoint), "--max-wall-s", "60"]) == 0
    assert "stopped on the wall-time budget" not in capsys.readouterr().out
    _assert_same_run(straight.checkpoint, first.checkpoint)
    assert _load(first.checkpoint)["stopped_on"] == "episodes"


def test_a_budget_that_never_binds_changes_nothing(tmp_path: Path) -> None:
    """Same seed, no budget and one far above the run's time: the same run bit for bit."""
    tiny = {**TINY, "eval_every_episodes": 4}
    none = train(make_args("paper", episodes=8, out_dir=str(tmp_path / "a"), **tiny))
    large = train(make_args("paper", episodes=8, max_wall_s=1e6, out_dir=str(tmp_path / "b"),
                            **tiny))  # fmt: skip
    _assert_same_run(none.checkpoint, large.checkpoint)
    assert none.stopped_on == large.stopped_on == "episodes"
    assert _load(none.checkpoint)["stopped_on"] == _load(large.checkpoint)["stopped_on"]


def test_a_resume_of_a_run_without_budget_refuses_one(per_uav: Path, capsys) -> None:
    """0 is no limit: any budget is lower. 0 itself may be given."""
    assert main(["train", "--resume", str(per_uav), "--max-wall-s", "100"]) == 2
    err = capsys.readouterr().err
    assert "--max-wall-s 100 with --resume" in err and "--max-wall-s 0 (no limit)" in err
    assert main(["train", "--resume", str(per_uav), "--max-wall-s", "0"]) == 0
