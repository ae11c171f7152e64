"""`--resume` of the deep-set (fleet-agnostic) trainer: N episodes straight and N/2 resumed to N
are the same run bit for bit (weights, optimizer, replay, generators, counters, scalars), and
checkpoints it cannot continue are refused, naming why."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import torch

from uavctl.cli import main
from uavctl.train import fleet
from uavctl.train.dqn import make_args, train
from uavctl.train.fleet import CHECKPOINT_FORMAT, train_fleet

from .checkpoint_checks import assert_same as _assert_same
from .checkpoint_checks import load_checkpoint as _load
from .checkpoint_checks import scalar_rows as _scalars

# tiny random fleets: 2-3 UAVs, 200-300 UEs, 2-3 km, windows of 4 instants, 2 episodes a batch
TINY: dict[str, Any] = dict(
    fleet_max_uavs=3,
    fleet_max_ues=300,
    fleet_max_area_m=3000.0,
    fleet_instants=12,
    fleet_window_instants=4,
    n_envs=2,
    learning_starts=16,
    batch_size=16,
    transitions_per_update=5,  # not a divisor of a batch: updates pend across batches
    target_update_steps=5,
    buffer_size=400,
    hidden_sizes=(16,),
    set_hidden=8,
    eval_every_episodes=2,
    checkpoint_every_episodes=2,
    validation_seeds=(101,),
    max_wall_s=0.0,
    seed=4,
    progress=False,
)


@pytest.mark.parametrize("eval_every", [3, 5])
def test_resume_continues_the_deep_set_run_identically(tmp_path: Path, eval_every: int) -> None:
    """Episodes come 2 a batch. eval_every 3: the first run validates in its loop at 4 (next at
    7), then once more at its end; 5: it validates only at its end (at 4, which picks the best
    weights of that run), the straight run at 6 and 8. Either way the resume continues the
    loop, not the end-of-run checks."""
    tiny = {**TINY, "eval_every_episodes": eval_every}
    straight = train(
        make_args("dqn-fleet", episodes=8, out_dir=str(tmp_path), run_name="a", **tiny)
    )
    first = train(make_args("dqn-fleet", episodes=4, out_dir=str(tmp_path), run_name="b", **tiny))
    # resumed from the command line without --preset: the checkpoint picks the trainer
    assert main(["train", "--resume", str(first.checkpoint), "--episodes", "8"]) == 0
    a, b = _load(straight.checkpoint), _load(first.checkpoint)
    assert a["format"] == b["format"] == CHECKPOINT_FORMAT
    assert a["complete"] and b["complete"]
    assert a["episode"] == b["episode"] == 8 and a["update_step"] > 0
    assert b["loop"]["episode"] == 8
    if eval_every == 5:  # the first run's own best (at its end, 4) beat what the straight run
        # found at 6 and 8: a resume that kept it would export other weights
        assert 4 not in (a["best_episode"], b["best_episode"])
    # the learner, both generators, the best weights and every counter
    for key in (
        "q_net",
        "target_net",
        "optimizer",
        "replay",
        "torch_generator",
        "update_step",
        "numpy_rng_json",
        "best_q_net",
        "best_episode",
        "best_val_ratio_to_held",
        "global_step",
        "agent_steps",
        "loop",
    ):
        _assert_same(a[key], b[key], key)
    assert ("loop_best_q_net" in a) == ("loop_best_q_net" in b)
    if "loop_best_q_net" in a:
        _assert_same(a["loop_best_q_net"], b["loop_best_q_net"], "loop_best_q_net")
    # the scalars: the first run's end-of-run validation row was rolled back, not kept twice
    assert _scalars(straight.run_dir) == _scalars(first.run_dir)
    assert len(_scalars(first.run_dir)) > 20
    # the resume is recorded with the run
    resumed_args = (first.run_dir / "args.json").read_text()
    assert '"episodes": 8' in resumed_args and "--resume" in resumed_args


def test_checkpoints_it_cannot_continue_are_refused(tmp_path: Path, capsys) -> None:
    run = train(make_args("dqn-fleet", episodes=2, out_dir=str(tmp_path), run_name="r", **TINY))
    ckpt = _load(run.checkpoint)
    # a checkpoint of the deep-set trainer before resume existed: exactly what it used to write
    v1_keys = (
        "complete", "args_json", "network_json", "trained_ranges_json", "q_net", "best_q_net",
        "best_episode", "best_val_ratio_to_held", "episode", "global_step", "agent_steps",
        "update_step", "wall_s",
    )  # fmt: skip
    old = {"format": "uavctl-fleet-checkpoint-1", **{k: ckpt[k] for k in v1_keys}}
    old_path = tmp_path / "old" / "checkpoint.pt"
    old_path.parent.mkdir()
    torch.save(old, old_path)
    assert main(["train", "--resume", str(old_path), "--episodes", "4"]) == 2
    err = capsys.readouterr().err
    assert (
        f"--resume {old_path}: a deep-set checkpoint of format 'uavctl-fleet-checkpoint-1'" in err
    )
    assert "cannot continue" in err and "uavctl export" in err
    # it still exports
    assert main(["export", str(old_path), "--out", str(tmp_path / "bundle")]) == 0
    # the other trainer's checkpoint, handed to this one
    resume = make_args("dqn-fleet", resume=str(old_path), **TINY)
    with pytest.raises(ValueError, match=r"a per-UAV DQN checkpoint .* not one of the deep-set"):
        train_fleet(resume, {"format": "uavctl-dqn-checkpoint-1"})
    with pytest.raises(ValueError, match="not a uavctl training checkpoint"):
        train_fleet(resume, {"format": "something-else"})


def test_a_resume_may_raise_the_wall_budget_never_lower_it(tmp_path: Path, capsys) -> None:
    """`--max-wall-s` is the run's total: a lower one is refused naming the flag, the value
    given and the checkpoint's (it used to be taken); a higher one, or 0 (no limit), is taken."""
    tiny = {**TINY, "max_wall_s": 1e6}  # far above this run's time: it ends on its episodes
    run = train(make_args("dqn-fleet", episodes=2, out_dir=str(tmp_path), run_name="r", **tiny))
    assert main(["train", "--resume", str(run.checkpoint), "--max-wall-s", "500000"]) == 2
    err = capsys.readouterr().err
    assert f"--max-wall-s 500000 with --resume {run.checkpoint}: lower than the checkpoint's" in err
    assert "--max-wall-s 1000000; a resume may only raise" in err
    assert '"max_wall_s": 1000000.0' in _load(run.checkpoint)["args_json"]  # untouched
    assert main(["train", "--resume", str(run.checkpoint), "--max-wall-s", "2e6"]) == 0
    assert '"max_wall_s": 2000000.0' in _load(run.checkpoint)["args_json"]
    assert main(["train", "--resume", str(run.checkpoint), "--max-wall-s", "0"]) == 0
    assert '"max_wall_s": 0.0' in _load(run.checkpoint)["args_json"]
    assert _load(run.checkpoint)["stopped_on"] == "episodes"


def test_a_deep_set_run_its_budget_stopped_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The trainer's clock stepped 10 s a training batch (one scenario draw each), 25 s of
    budget: 3 batches (6 episodes of 8), then the end; checkpoint, scalars and bundle say why."""
    now = [0.0]
    monkeypatch.setattr(fleet, "time", SimpleNamespace(perf_counter=lambda: now[0]))
    real_draw = fleet.random_fleet_scenario

    def draw(args: Any, index: int) -> Any:
        if 0 < index < fleet.VALIDATION_INDEX_BASE:  # a training draw (0: the shape probe)
            now[0] += 10.0
        return real_draw(args, index)

    monkeypatch.setattr(fleet, "random_fleet_scenario", draw)
    tiny = {**TINY, "max_wall_s": 25.0}
    run = train(make_args("dqn-fleet", episodes=8, out_dir=str(tmp_path), run_name="r", **tiny))
    assert run.episodes == 6 and run.stopped_on == "max_wall_s"
    ckpt = _load(run.checkpoint)
    assert ckpt["complete"] and (ckpt["episode"], ckpt["stopped_on"]) == (6, "max_wall_s")
    assert any(r[2:] == ("run/stopped_on_max_wall_s", "25") for r in _scalars(run.run_dir))
    bundle = fleet.export_fleet_checkpoint(ckpt, run.checkpoint, tmp_path / "bundle")
    progress = json.loads((bundle / "policy.json").read_text())["training_progress"]
    assert (progress["stopped_on"], progress["episodes"]) == ("max_wall_s", 6)
