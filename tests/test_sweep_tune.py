"""`uavctl sweep` on Ray Tune: the same numbers as training and evaluating each trial directly,
ASHA's early stopping recorded per trial, and `--resume` continuing an interrupted sweep through
`Tuner.restore` without rerunning finished trials."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray.tune", reason="ray[tune] not installed: pip install 'uavctl[ray]'")

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ray_local():
    import ray

    from uavctl.distributed import init_ray

    init_ray(num_cpus=2)
    yield ray
    ray.shutdown()


def _config(tmp_path: Path, name: str, body: str) -> Path:
    path = tmp_path / f"{name}.toml"
    scenario = ROOT / "sweeps/tiny_scenario.toml"
    path.write_text(f'name = "{name}"\nscenarios = ["{scenario}"]\n{body}')
    return path


def test_tune_results_equal_the_direct_trials(ray_local, tmp_path: Path) -> None:
    from uavctl.sweep import load_config, run_sweep, run_trial, trials

    cfg = load_config(ROOT / "sweeps/tiny.toml")  # the 2 × 2 grid of the CI
    summary = run_sweep(cfg, tmp_path / "tune", log=lambda *_: None)
    assert summary["trials"] == summary["completed"] == 4
    for trial in trials(cfg):
        direct = run_trial(cfg, trial, str(tmp_path / "direct"))  # no Ray, no Tune
        tuned = json.loads(
            (tmp_path / "tune/trials" / trial.trial_id / "eval_summary.json").read_text()
        )
        assert tuned["sum_rate_bps"] == direct["sum_rate_bps"], trial.trial_id
        assert tuned["references_bps"] == direct["references_bps"]
    assert (tmp_path / "tune/tune").is_dir()  # Tune's experiment state, for --resume
    out = tmp_path / "tune"
    for name in ("results.csv", "table.csv", "table.md", "sum_rate.png", "best.json"):
        assert (out / name).is_file(), name
    assert (out / "best_bundle" / "policy.json").is_file()
    assert len((out / "results.csv").read_text().splitlines()) == 1 + 4
    # run again on the same folder: nothing reruns when every bundle and summary is there
    logged: list[str] = []
    again = run_sweep(cfg, out, log=logged.append, resume=True)
    assert again["completed"] == 4 and "0 to run" in logged[0]


def test_rungs_are_one_straight_training(tmp_path: Path) -> None:
    """Training cut into rungs (each resuming the last) ends with the straight run's weights."""
    import dataclasses

    from uavctl.sweep import load_config, rung_targets, train_in_rungs, trials

    assert rung_targets(16, 4, 4) == [4, 8, 12, 16]
    assert rung_targets(16, 4, 8) == [4, 8, 12, 16]  # never less than one batch
    assert rung_targets(10, 4, 2) == [8, 10]
    cfg = load_config(ROOT / "sweeps/tiny.toml")
    cfg = dataclasses.replace(cfg, train={**cfg.train, "episodes": 12})
    trial = trials(cfg)[0]
    reports: list[int] = []

    def report(_rung: int, episodes: int, _result: object) -> None:
        reports.append(episodes)

    cut, _ = train_in_rungs(dataclasses.replace(cfg, rungs=3), trial, tmp_path / "cut", report)
    straight, _ = train_in_rungs(
        dataclasses.replace(cfg, early_stopping="none"), trial, tmp_path / "straight"
    )
    assert reports == [4, 8]
    assert cut.episodes == straight.episodes == 12
    import torch

    a = torch.load(cut.checkpoint, weights_only=True)["q_net"]
    b = torch.load(straight.checkpoint, weights_only=True)["q_net"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_asha_records_every_trial_as_finished_or_stopped(ray_local, tmp_path: Path) -> None:
    from uavctl.sweep import load_config, run_sweep

    path = _config(
        tmp_path,
        "asha",
        """preset = "paper"
seeds = [1]
[train]
episodes = 16
n_envs = 4
instants = 10
eval_every_episodes = 0
checkpoint_every_episodes = 4
learning_starts = 20
[grid]
learning_rate = [0.05, 0.01, 0.001, 0.0001]
gamma = [0.5, 0.9]
[eval]
instants = 6
seeds = [101]
planners = ["fixed"]
[schedule]
early_stopping = "asha"
rungs = 4
grace_rungs = 1
reduction_factor = 2
""",
    )
    cfg = load_config(path)
    out = tmp_path / "out"
    summary = run_sweep(cfg, out, log=lambda *_: None)
    assert summary["completed"] + summary["stopped"] == summary["trials"] == 8
    assert summary["completed"] >= 1
    assert summary["stopped"] >= 1  # 8 trials, rungs at 4, 8, 12 episodes: ASHA cuts some
    for d in (out / "trials").iterdir():
        finished = (d / "eval_summary.json").is_file()
        stopped = (d / "stopped.json").is_file()
        assert finished != stopped, d.name
        assert (d / "bundle" / "policy.json").is_file() == finished
        if stopped:
            rec = json.loads((d / "stopped.json").read_text())
            assert rec["episodes"] in (4, 8, 12)
    table = (out / "table.md").read_text()
    assert "| `" in table


@pytest.mark.slow
def test_interrupted_sweep_resumes_with_tuner_restore(tmp_path: Path) -> None:
    config = ROOT / "sweeps/tiny.toml"
    out = tmp_path / "sweep"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "uavctl", "sweep", str(config), "--out", str(out),
           "--num-cpus", "1"]  # fmt: skip
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if list(out.glob("trials/*/eval_summary.json")):
            break
        time.sleep(0.5)
    assert proc.poll() is None, proc.stdout.read().decode() if proc.stdout else ""
    proc.send_signal(signal.SIGINT)  # Ctrl-C: Tune saves its experiment state
    proc.wait(timeout=120)
    finished = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("trials/*/eval_summary.json")}
    assert 1 <= len(finished) < 4
    assert (out / "tune").is_dir()
    again = subprocess.run([*cmd, "--resume"], env=env, capture_output=True, text=True, timeout=400)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "restoring Ray Tune's experiment" in again.stdout
    done = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("trials/*/eval_summary.json")}
    assert len(done) == 4
    for name, mtime in finished.items():
        assert done[name] == mtime, f"{name} was rerun"
