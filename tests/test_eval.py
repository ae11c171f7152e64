"""`uavctl eval` end to end on a short horizon."""

import csv
import json

import numpy as np
import pytest

from uavctl.cli import main
from uavctl.evaluation import run_evaluation
from uavctl.scenario import load_scenario


@pytest.fixture(scope="module")
def eval_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    argv = [
        "eval",
        "--scenario",
        "scenarios/small.toml",
        "--instants",
        "12",
        "--no-progress",
        "--out",
        str(out),
    ]
    for planner in ("off", "fixed", "kmeans", "exhaustive"):
        argv += ["--planner", planner]
    assert main(argv) == 0
    return out


def test_eval_writes_every_output(eval_dir):
    for name in ("sum_rate.csv", "summary.json", "sum_rate.png", "snapshot.png", "table.md"):
        assert (eval_dir / name).stat().st_size > 0, name
    rows = list(csv.reader((eval_dir / "sum_rate.csv").open()))
    assert rows[0] == ["instant", "off_bps", "fixed_bps", "kmeans_bps", "exhaustive_bps"]
    assert len(rows) == 13
    summary = json.loads((eval_dir / "summary.json").read_text())
    assert summary["scenario"] == "small"
    assert set(summary["planners"]) == {"off", "fixed", "kmeans", "exhaustive"}
    for entry in summary["planners"].values():
        assert entry["mean_sum_rate_bps"] > 0 and entry["decision_ms_median"] >= 0
    assert (eval_dir / "sum_rate.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| exhaustive |" in (eval_dir / "table.md").read_text()


def test_eval_orders_methods_as_expected(eval_dir):
    p = json.loads((eval_dir / "summary.json").read_text())["planners"]
    # the exhaustive optimum is optimal on the mean channel; with fading it still leads on average
    assert p["exhaustive"]["mean_sum_rate_bps"] >= p["kmeans"]["mean_sum_rate_bps"]
    assert p["exhaustive"]["mean_sum_rate_bps"] >= p["fixed"]["mean_sum_rate_bps"]
    assert p["off"]["mean_sum_rate_bps"] < p["fixed"]["mean_sum_rate_bps"]


def test_same_seed_same_numbers_other_seed_other_numbers():
    s = load_scenario("scenarios/small.toml")
    a = run_evaluation(s, ["kmeans"], instants=6, seed=4, progress=False)
    b = run_evaluation(s, ["kmeans"], instants=6, seed=4, progress=False)
    c = run_evaluation(s, ["kmeans"], instants=6, seed=5, progress=False)
    assert np.array_equal(a.traces[0].sum_rate_bps, b.traces[0].sum_rate_bps)
    assert not np.array_equal(a.traces[0].sum_rate_bps, c.traces[0].sum_rate_bps)


def test_planners_share_the_channel():
    s = load_scenario("scenarios/small.toml")
    r = run_evaluation(s, ["fixed", "fixed"], instants=5, progress=False)
    assert np.array_equal(r.traces[0].sum_rate_bps, r.traces[1].sum_rate_bps)


def test_bad_planner_and_scenario_are_clear_errors(tmp_path, capsys):
    assert main(["eval", "--scenario", "nope.toml", "--out", str(tmp_path)]) == 2
    assert "nope.toml: no such scenario file" in capsys.readouterr().err
    assert (
        main(
            [
                "eval",
                "--scenario",
                "scenarios/small.toml",
                "--planner",
                "magic",
                "--instants",
                "2",
                "--no-progress",
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )
    assert "unknown planner 'magic'" in capsys.readouterr().err


@pytest.mark.parametrize(
    "command", ["eval", "sim", "train", "export", "run", "demo", "replay", "reproduce", "sweep"]
)
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    assert "usage: uavctl" in capsys.readouterr().out
