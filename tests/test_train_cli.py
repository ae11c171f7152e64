"""`uavctl train`'s command line, parsed by tyro from `uavctl.train.dqn.Args` (issue 15).

The hand-written field-docstring parser and argparse flag builder it replaced turned each command
line below into exactly the `Args` written out here (checked side by side at the switch); the
expected values are spelled out, never taken from the parser. A preset fills only the fields the
command line does not set, wherever `--preset` stands in it.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
import shlex
import typing
from pathlib import Path

import pytest

from tests.test_cli import own_argv_help
from uavctl.cli import main
from uavctl.commands.train import TrainCommand, parse_command
from uavctl.train.dqn import PRESETS, Args, PresetName, given_fields, parse_args

ROOT = Path(__file__).resolve().parents[1]

# dqn-grid's settings, written out (a changed preset must change this test too)
DQN_GRID = dict(
    preset="dqn-grid", encoding="grid", encoding_version=2, grid_cells=8, hidden_sizes=(64, 64),
    buffer_size=50_000, batch_size=128, target_update_steps=500, learning_rate=1e-3,
    epsilon_start=0.5, epsilon_end=0.02, epsilon_decay_episodes=96, double_dqn=True,
    loss="huber", updates_per_instant=2, validation_seeds=(101, 102, 103),
)  # fmt: skip

CASES: list[tuple[str, dict[str, typing.Any]]] = [
    ("", {}),
    ("--preset paper", {}),
    ("--preset dqn-grid", DQN_GRID),
    ("--preset=dqn-grid", DQN_GRID),
    # flags win over the preset, whether they come before or after it
    (
        "--learning-rate 0.01 --preset dqn-grid --no-double-dqn --hidden-sizes 32 --loss mse",
        {
            **DQN_GRID,
            "learning_rate": 0.01,
            "double_dqn": False,
            "hidden_sizes": (32,),
            "loss": "mse",
        },
    ),
    (
        "--seed 7 --episodes 512 --n-envs 16 --instants 50 --scenario small --device cpu "
        "--torch-threads 2",
        {
            "seed": 7,
            "episodes": 512,
            "n_envs": 16,
            "instants": 50,
            "scenario": "small",
            "device": "cpu",
            "torch_threads": 2,
        },
    ),
    ("--double-dqn", {"double_dqn": True}),
    ("--no-progress", {"progress": False}),
    ("--progress", {"progress": True}),
    ("--no-double-dqn --preset dqn-grid", {**DQN_GRID, "double_dqn": False}),
    (
        "--hidden-sizes 64 64 32 --validation-seeds 101 102 103",
        {"hidden_sizes": (64, 64, 32), "validation_seeds": (101, 102, 103)},
    ),
    (
        "--gamma 0.95 --epsilon-start 0.3 --epsilon-end 0.05 --epsilon-decay-episodes 64 "
        "--max-grad-norm 0 --patch-cell-m 125.5",
        {
            "gamma": 0.95,
            "epsilon_start": 0.3,
            "epsilon_end": 0.05,
            "epsilon_decay_episodes": 64,
            "max_grad_norm": 0.0,
            "patch_cell_m": 125.5,
        },
    ),
    (
        "--resume runs/r/checkpoint.pt --episodes 1024",
        {"resume": "runs/r/checkpoint.pt", "episodes": 1024},
    ),
    ("--resume runs/r/checkpoint.pt", {"resume": "runs/r/checkpoint.pt"}),
    # docs/dqn.md, the shipped dqn-crowd bundle's command
    (
        "--preset dqn-grid --encoding ego --encoding-version 1 --reward rate-change "
        "--train-variants 64 --validation-variants 3 --seed 1 --episodes 256 "
        "--run-name abl_ego_rc_var",
        {
            **DQN_GRID,
            "encoding": "ego",
            "encoding_version": 1,
            "reward": "rate-change",
            "train_variants": 64,
            "validation_variants": 3,
            "seed": 1,
            "episodes": 256,
            "run_name": "abl_ego_rc_var",
        },
    ),
    (
        "--preset paper --seed 1 --episodes 512 --validation-seeds 101 102 103 "
        "--eval-every-episodes 16 --run-name paper_val_s1_e512 --out-dir elsewhere",
        {
            "seed": 1,
            "episodes": 512,
            "validation_seeds": (101, 102, 103),
            "eval_every_episodes": 16,
            "run_name": "paper_val_s1_e512",
            "out_dir": "elsewhere",
        },
    ),
]


def expected(changes: dict[str, typing.Any], argv: list[str]) -> Args:
    return dataclasses.replace(Args(), **changes, command=["uavctl", "train", *argv])


@pytest.mark.parametrize(("line", "changes"), CASES, ids=[c[0] or "(none)" for c in CASES])
def test_command_lines_parse_to_the_written_args(line, changes):
    argv = shlex.split(line)
    want = expected(changes, argv)
    assert parse_command(argv).settings == want  # `uavctl train`
    assert parse_args(argv) == want  # `python -m uavctl.train.dqn`, the same Args


def test_the_paper_defaults_written_out():
    """`uavctl train` with no flag: the paper's DQN (Section VI), as the old parser gave it."""
    args = parse_command([]).settings
    assert (args.preset, args.encoding, args.encoding_version, args.hidden_sizes) == (
        "paper", "xy", 1, (10,),
    )  # fmt: skip
    assert (args.buffer_size, args.batch_size, args.target_update_steps) == (2000, 50, 200)
    assert (args.learning_rate, args.gamma, args.epsilon_start, args.epsilon_end) == (
        0.01, 0.9, 0.1, 0.1,
    )  # fmt: skip
    assert (args.double_dqn, args.loss, args.progress, args.validation_seeds) == (
        False, "mse", True, (),
    )  # fmt: skip
    assert (args.episodes, args.n_envs, args.seed, args.out_dir, args.run_name) == (
        256, 8, 1, "runs", "",
    )  # fmt: skip


def test_command_flags_beside_the_settings():
    argv = shlex.split(
        "--preset dqn-grid --out runs/x --bundle-out policies/y --onnx --seed 2 "
        "--from-runs runs/a runs/b --init paper-dqn --gradient-steps 30 "
        "--learn-set gamma=0.8 --learn-set epsilon=0.05"
    )
    cmd = parse_command(argv)
    assert (cmd.out, cmd.bundle_out, cmd.onnx) == (Path("runs/x"), Path("policies/y"), True)
    assert cmd.runs.from_runs == ["runs/a", "runs/b"] and cmd.runs.init == "paper-dqn"
    assert cmd.runs.gradient_steps == 30
    assert cmd.runs.learn_set == ["gamma=0.8", "epsilon=0.05"]
    assert cmd.settings == expected({**DQN_GRID, "seed": 2}, argv)
    plain = parse_command([])
    assert (plain.out, plain.bundle_out, plain.onnx, plain.runs.from_runs) == (None, None, False,
                                                                               None)  # fmt: skip
    assert plain.runs.learn_set == [] and plain.runs.init is None


def test_preset_names_are_the_presets():
    assert typing.get_args(PresetName) == tuple(PRESETS)


def test_given_fields():
    argv = ["--seed", "3", "--no-progress", "--out-dir=x", "--run_name", "r", "--out", "o", "7"]
    assert given_fields(argv) == {"seed", "progress", "out_dir", "run_name"}
    assert given_fields(["--", "--seed"]) == set()


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--preset", "grid"], "dqn-grid"),  # not a preset: the choices are named
        (["--episodes", "many"], "--episodes"),
        (["--hidden-sizes", "64", "x"], "--hidden-sizes"),
        (["--unknown-flag", "1"], "--unknown-flag"),
    ],
)
def test_bad_flags_are_refused_before_any_work(argv, needle, capsys, monkeypatch):
    import uavctl.train.dqn

    monkeypatch.setattr(uavctl.train.dqn, "train", lambda *a, **k: pytest.fail("trained"))
    with pytest.raises(SystemExit) as info:
        main(["train", *argv])
    assert info.value.code == 2
    assert needle in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--hidden-sizes"], "--hidden-sizes: give at least one width"),
        (["--from-runs", "--init", "paper-dqn", "--out", "x"], "--from-runs: give at least one"),
        (["--out", "a/b", "--run-name", "c"], "--out: give either"),
        (["--out", "a/b", "--out-dir", "runs"], "--out: give either"),  # even the default value
        (["--max-wall-s", "-5"], "--max-wall-s -5: must be ≥ 0 (0: no limit)"),
        (["--max-wall-s", "nan"], "--max-wall-s nan: must be ≥ 0"),
        (["--resume", "x.pt", "--max-wall-s", "-1"], "--max-wall-s -1: must be ≥ 0"),
    ],
)
def test_empty_lists_and_clashing_outputs_are_refused(argv, needle, capsys, monkeypatch, tmp_path):
    import uavctl.train.dqn

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(uavctl.train.dqn, "train", lambda *a, **k: pytest.fail("trained"))
    assert main(["train", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert list(tmp_path.iterdir()) == []


def _help_flags(options: dict[str, str]) -> set[str]:
    return {f.split()[0] for head in options for f in head.split(", ")}


def test_help_shows_every_field_with_its_docstring_and_default(capsys, monkeypatch):
    options = own_argv_help("train", capsys, monkeypatch)
    by_flag = {f.split()[0]: text for head, text in options.items() for f in head.split(", ")}
    recorded = {"command", "resume_commands"}  # recorded, not settings: no flag
    fields = [f for f in dataclasses.fields(Args) if f.name not in recorded]
    want = {"--" + f.name.replace("_", "-") for f in fields}
    for cls in (TrainCommand, TrainCommand.__dataclass_fields__["runs"].default_factory):
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            if f.name not in ("settings", "runs"):
                want.add("--" + f.name.replace("_", "-"))
    got = _help_flags(options) - {"-h", "--help"}
    # every on/off setting comes as --x / --no-x
    bool_pairs = {"--no-" + f.name.replace("_", "-") for f in fields if f.type in (bool, "bool")}
    assert {"--no-double-dqn", "--no-progress", "--no-share-weights"} <= bool_pairs
    assert got == want | bool_pairs
    # each field's docstring (its first words) and its default, units included
    assert "Adam learning rate α (paper: 0.01) (default: 0.01)" in by_flag["--learning-rate"]
    assert (
        "cell side (m) of the `grid` v2 / `ego` fine patch (default: 250.0)"
        in by_flag["--patch-cell-m"]
    )
    presets = "{paper,dqn-grid,dqn-fleet}"
    assert "(default: paper)" in by_flag["--preset"] and presets in " ".join(options)
    assert (
        "ε at the first episode" in by_flag["--epsilon-start"]
        and "90 % greedy" in by_flag["--epsilon-start"]
    )
    assert "(default: 10)" in by_flag["--hidden-sizes"]


def test_help_shows_the_chosen_presets_defaults(capsys, monkeypatch):
    options = own_argv_help("train", capsys, monkeypatch, ("--preset", "dqn-grid"))
    by_flag = {f.split()[0]: text for head, text in options.items() for f in head.split(", ")}
    assert "(default: 0.001)" in by_flag["--learning-rate"]
    assert "(default: 64 64)" in by_flag["--hidden-sizes"]
    assert "(default: True)" in by_flag["--double-dqn"]


def _documented_train_commands() -> list[tuple[str, list[str]]]:
    """Every `uavctl train …` command line in README.md and docs/ (continuation lines joined)."""
    found = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = re.sub(r"\\\n\s*", " ", path.read_text())
        for line in text.splitlines():
            line = line.strip().removeprefix("$ ")
            if not line.startswith("uavctl train ") or "[" in line:  # `[--opt]`: a synopsis
                continue
            argv = shlex.split(line.split(" #")[0])[2:]
            if "--help" not in argv:
                found.append((f"{path.name}: {line}", argv))
    return found


DOCUMENTED = _documented_train_commands()


def test_the_docs_have_train_commands():
    assert len(DOCUMENTED) >= 8, DOCUMENTED


@pytest.mark.parametrize(("where", "argv"), DOCUMENTED, ids=[d[0][:60] for d in DOCUMENTED])
def test_documented_commands_still_parse(where, argv):
    cmd = parse_command(argv)
    for flag, value in itertools.pairwise(argv):  # each `--flag VALUE` lands in its field
        if flag.startswith("--") and not value.startswith("--"):
            name = flag[2:].replace("-", "_")
            where_field = cmd.settings if hasattr(cmd.settings, name) else cmd
            if hasattr(where_field, name):
                got = getattr(where_field, name)
                got = got[0] if isinstance(got, tuple) else got
                assert str(got) == value or got == type(got)(value), (where, flag, got)


def test_an_empty_seed_list_clears_the_presets_validation():
    # new with tyro (argparse wanted at least one seed): dqn-grid without its validation walks
    argv = ["--preset", "dqn-grid", "--validation-seeds", "--seed", "2"]
    assert parse_command(argv).settings == expected(
        {**DQN_GRID, "validation_seeds": (), "seed": 2}, argv
    )
