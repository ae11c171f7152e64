"""`uavctl train` writes TensorBoard event files beside scalars.csv when the `tensorboard` extra is
installed, with the same scalars."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

pytest.importorskip(
    "tensorboard", reason="tensorboard is not installed: pip install 'uavctl[tensorboard]'"
)

ROOT = Path(__file__).resolve().parents[1]


def test_train_writes_event_files_with_the_csv_scalars(tmp_path: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from uavctl.cli import main

    run = tmp_path / "run"
    code = main(
        ["train", "--scenario", str(ROOT / "sweeps/tiny_scenario.toml"), "--episodes", "8",
         "--n-envs", "4", "--instants", "5", "--eval-every-episodes", "4", "--learning-starts",
         "5", "--no-progress", "--out", str(run)]
    )  # fmt: skip
    assert code == 0
    events = list((run / "tb").glob("events.out.tfevents.*"))
    assert events, "no TensorBoard event file"
    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    with (run / "scalars.csv").open() as f:
        rows = list(csv.DictReader(f))
    names = {r["name"] for r in rows}
    assert "charts/eval_sum_rate_bps" in names
    assert names <= set(acc.Tags()["scalars"])
    want = [float(r["value"]) for r in rows if r["name"] == "charts/eval_sum_rate_bps"]
    got = [e.value for e in acc.Scalars("charts/eval_sum_rate_bps")]
    assert got == pytest.approx(want, rel=1e-5)
