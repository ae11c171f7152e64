"""The CLI's shared rules (issues 14 and 15): inputs checked before any work, no command writes into
an existing result, defaults shown in every --help, shipped data found from any folder, the
version, file modes, the reproduce report's revision.

Every refused input must give exit status 2, one line on stderr naming the flag (or file) and the
value, and leave the working folder as it was.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from uavctl.cli import COMMANDS, OWN_ARGV, DefaultsHelpFormatter, build_parser, main

ROOT = Path(__file__).resolve().parents[1]
TINY = str(ROOT / "sweeps/tiny_scenario.toml")
VEHICLES = [f"udpin:127.0.0.1:{14640 + k}" for k in range(4)]
VEHICLE_FLAGS = [x for v in VEHICLES for x in ("--vehicle", v)]


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() if p.is_file() else b"<dir>"
        for p in sorted(root.rglob("*"))
    }


def refused(argv: list[str], capsys, cwd: Path, *needles: str) -> str:
    """Run `uavctl ARGV` in `cwd`; assert status 2, one stderr line with `needles`, no writes."""
    before = _tree(cwd)
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, f"exit {code}, stderr {err!r}"
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, (needle, err)
    assert _tree(cwd) == before, "a refused command wrote something"
    return err


@pytest.fixture
def empty_cwd(tmp_path, monkeypatch) -> Path:
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return work


@pytest.fixture
def no_work(monkeypatch):
    """Any evaluation, flight or training started is a failure: checks come first."""

    def forbidden(*_a, **_k):
        raise AssertionError("work started before the input was checked")

    import uavctl.controller
    import uavctl.evaluation
    import uavctl.train.dqn
    from uavctl.commands import demo

    monkeypatch.setattr(uavctl.evaluation, "run_evaluation", forbidden)
    monkeypatch.setattr(uavctl.controller, "run_controller", forbidden)
    monkeypatch.setattr(uavctl.train.dqn, "train", forbidden)
    monkeypatch.setattr(demo, "running_flight_sim", forbidden)
    monkeypatch.setattr(demo, "launch_homes", forbidden)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """A real, tiny training checkpoint (2 UAVs, 4 episodes of 5 instants)."""
    from uavctl.train.dqn import make_args, train

    out = tmp_path_factory.mktemp("ckpt")
    args = make_args(
        "paper", scenario=TINY, episodes=4, n_envs=4, instants=5, eval_every_episodes=0,
        checkpoint_every_episodes=4, learning_starts=5, out_dir=str(out), run_name="r",
        progress=False,
    )  # fmt: skip
    return train(args).checkpoint


# --- 14.8: inputs checked before any work ------------------------------------------------------


def test_misspelt_second_planner_fails_before_the_first_runs(empty_cwd, capsys, no_work):
    refused(
        ["eval", "--scenario", "paper", "--planner", "exhaustive", "--planner", "kmeens"],
        capsys, empty_cwd, "--planner kmeens", "unknown planner",
    )  # fmt: skip


def test_eval_instants_beyond_the_horizon(empty_cwd, capsys, no_work):
    refused(
        ["eval", "--scenario", "paper", "--instants", "9999"], capsys, empty_cwd,
        "--instants 9999", "T = 500",
    )  # fmt: skip


def test_demo_zero_instants(empty_cwd, capsys, no_work):
    refused(["demo", "--instants", "0"], capsys, empty_cwd, "--instants 0", "≥ 1")


@pytest.mark.parametrize("episodes", ["-3", "0"])
def test_train_non_positive_episodes(episodes, empty_cwd, capsys, no_work):
    refused(["train", "--episodes", episodes], capsys, empty_cwd, f"--episodes {episodes}")


def test_train_episodes_not_a_multiple_of_the_batch(empty_cwd, capsys, no_work):
    # 20 with 8 episodes stepped together ran 24 and recorded 20: refused, with the two choices
    refused(
        ["train", "--episodes", "20"], capsys, empty_cwd, "--episodes 20", "--n-envs 8", "16",
        "24",
    )  # fmt: skip


@pytest.mark.parametrize(
    ("url", "needle"),
    [
        ("udpin:0.0.0.0:abc", "port 'abc'"),
        ("udpin:0.0.0.0", "HOST:PORT"),
        ("udpin:0.0.0.0:70000", "70000"),
        ("bogus", "not a MAVLink URL"),
        ("udpin:0.0.0.0:14540#zero", "system id"),
    ],
)
def test_run_bad_vehicle_url(url, needle, empty_cwd, capsys, no_work):
    err = refused(
        ["run", "--vehicle", url, *VEHICLE_FLAGS[2:]], capsys, empty_cwd, f"--vehicle {url}", needle
    )
    assert "invalid literal" not in err


def test_run_wrong_vehicle_count(empty_cwd, capsys, no_work):
    refused(["run", "--vehicle", VEHICLES[0]], capsys, empty_cwd, "--vehicle", "4 UAVs")


def test_garbage_checkpoint_one_line(tmp_path, empty_cwd, capsys, no_work):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"this is not a checkpoint\n" * 10)
    refused(["export", str(garbage)], capsys, empty_cwd, str(garbage), "not a uavctl")
    refused(["train", "--resume", str(garbage)], capsys, empty_cwd, "--resume", str(garbage))


def test_bad_bundle_and_scenario_names(empty_cwd, capsys, no_work):
    refused(
        ["run", "--planner", "dqn:no-such-bundle", *VEHICLE_FLAGS],
        capsys, empty_cwd, "--planner dqn:no-such-bundle", "paper-dqn",
    )  # fmt: skip
    refused(["eval", "--scenario", "papr"], capsys, empty_cwd, "--scenario", "papr", "paper")


# --- 14.1: no command overwrites or mixes an existing result ------------------------------------


@pytest.fixture
def old_result(tmp_path) -> Path:
    d = tmp_path / "old"
    d.mkdir()
    (d / "summary.json").write_text('{"finished": true}\n')
    return d


def _out_refused(argv, capsys, cwd, old):
    refused(argv, capsys, cwd, "--out" if "--out" in argv else "", str(old), "already holds")
    assert sorted(p.name for p in old.iterdir()) == ["summary.json"]


def test_eval_refuses_an_existing_result(old_result, empty_cwd, capsys, no_work):
    _out_refused(
        ["eval", "--planner", "fixed", "--instants", "1", "--out", str(old_result)],
        capsys, empty_cwd, old_result,
    )  # fmt: skip


def test_run_refuses_an_existing_result(old_result, empty_cwd, capsys, no_work):
    _out_refused(["run", *VEHICLE_FLAGS, "--out", str(old_result)], capsys, empty_cwd, old_result)


def test_demo_refuses_an_existing_result(old_result, empty_cwd, capsys, no_work):
    argv = ["demo", "--instants", "3", "--out", str(old_result)]
    _out_refused(argv, capsys, empty_cwd, old_result)


def test_replay_refuses_an_existing_result(old_result, tmp_path, empty_cwd, capsys, no_work):
    run_dir = tmp_path / "a-run"
    run_dir.mkdir()
    _out_refused(["replay", str(run_dir), "--out", str(old_result)], capsys, empty_cwd, old_result)


def test_replay_never_writes_into_the_run_it_replays(old_result, empty_cwd, capsys, no_work):
    argv = ["replay", str(old_result), "--out", str(old_result)]
    _out_refused(argv, capsys, empty_cwd, old_result)


def test_reproduce_refuses_an_existing_result(old_result, empty_cwd, capsys, no_work):
    _out_refused(
        ["reproduce", "--instants", "1", "--out", str(old_result)], capsys, empty_cwd, old_result
    )


def test_export_refuses_an_existing_result(old_result, checkpoint, empty_cwd, capsys):
    argv = ["export", str(checkpoint), "--out", str(old_result)]
    _out_refused(argv, capsys, empty_cwd, old_result)


def test_train_refuses_existing_run_and_bundle_folders(old_result, empty_cwd, capsys, no_work):
    base = ["train", "--scenario", TINY, "--episodes", "8"]
    _out_refused([*base, "--out", str(old_result)], capsys, empty_cwd, old_result)
    refused(
        [*base, "--out-dir", str(old_result.parent), "--run-name", old_result.name],
        capsys, empty_cwd, str(old_result), "already holds",
    )  # fmt: skip
    refused(
        [*base, "--out", str(empty_cwd.parent / "new"), "--bundle-out", str(old_result)],
        capsys, empty_cwd, "--bundle-out", str(old_result),
    )  # fmt: skip


def test_train_from_runs_refuses_an_existing_bundle(old_result, tmp_path, empty_cwd, capsys):
    run_dir = tmp_path / "a-run"
    run_dir.mkdir()
    refused(
        ["train", "--from-runs", str(run_dir), "--init", "paper-dqn", "--out", str(old_result)],
        capsys, empty_cwd, "--out", str(old_result),
    )  # fmt: skip


def test_sweep_refuses_an_existing_result_and_resumes_only_its_own(
    old_result, tmp_path, empty_cwd, capsys
):
    config = str(ROOT / "sweeps/tiny.toml")
    _out_refused(["sweep", config, "--out", str(old_result)], capsys, empty_cwd, old_result)
    refused(
        ["sweep", config, "--out", str(old_result), "--resume"], capsys, empty_cwd,
        str(old_result), "no sweep",
    )  # fmt: skip
    other = tmp_path / "other-sweep"
    other.mkdir()
    (other / "sweep.json").write_text(json.dumps({"name": "something else"}))
    refused(
        ["sweep", config, "--out", str(other), "--resume"], capsys, empty_cwd, str(other),
        "another config",
    )  # fmt: skip


def test_default_output_folders_are_always_new(tmp_path, monkeypatch):
    from uavctl.io import fresh_output_dir, output_dir

    monkeypatch.chdir(tmp_path)
    made = {fresh_output_dir("eval") for _ in range(5)}  # same second: five distinct folders
    assert len(made) == 5 and all(p.is_dir() and not any(p.iterdir()) for p in made)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert output_dir(empty, "eval") == empty  # an empty folder is fine
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="not a folder"):
        output_dir(tmp_path / "file", "eval")


# --- 14.9: file modes, reproduce's revision ------------------------------------------------------


def test_result_files_get_the_normal_umask(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uavctl.io import atomic_savefig, atomic_write_json

    mask = os.umask(0o022)
    os.umask(mask)
    atomic_write_json(tmp_path / "a.json", {"x": 1})
    fig = plt.figure()
    atomic_savefig(fig, tmp_path / "a.png")
    plt.close(fig)
    for name in ("a.json", "a.png"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~mask, name


def test_reproduce_report_names_the_revision_or_says_there_is_none(tmp_path, monkeypatch):
    from uavctl import __version__
    from uavctl.reproduce import revision_text
    from uavctl.revision import git_revision

    outside = revision_text({"git_revision": None, "uavctl_version": __version__})
    assert "None" not in outside and "not a git checkout" in outside and __version__ in outside
    if (ROOT / ".git").exists():
        monkeypatch.chdir(tmp_path)  # the package's checkout, not the working folder's
        rev = git_revision()
        assert rev is not None and rev in revision_text({"git_revision": rev})


def test_installed_copy_has_no_revision(tmp_path):
    import shutil

    skip = shutil.ignore_patterns("__pycache__")
    shutil.copytree(ROOT / "uavctl", tmp_path / "uavctl", ignore=skip)
    out = subprocess.run(
        [sys.executable, "-c", "from uavctl.revision import version_text; print(version_text())"],
        cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(tmp_path)}, capture_output=True,
        text=True, check=True,
    )  # fmt: skip
    assert out.stdout.strip().endswith("(not a git checkout)"), out.stdout


# --- 15.4: --version ---------------------------------------------------------------------------


def test_version_prints_version_and_revision(capsys):
    from uavctl import __version__

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    text = capsys.readouterr().out.strip()
    assert text.startswith(f"uavctl {__version__} (")
    if (ROOT / ".git").exists():
        head = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
            text=True, check=True,
        ).stdout.strip()  # fmt: skip
        assert f"git {head}" in text


def test_changelog_starts_at_the_package_version():
    from uavctl import __version__

    text = (ROOT / "CHANGELOG.md").read_text()
    assert "## [0.1.0]" in text and f"[{__version__}]" in text


# --- 15.2: one vocabulary, defaults in every --help ---------------------------------------------


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def own_argv_help(command: str, capsys, monkeypatch, argv: tuple[str, ...] = ()) -> dict[str, str]:
    """`uavctl COMMAND [ARGV] --help` of a command that parses its own arguments (tyro): each
    option's flags (`--double-dqn, --no-double-dqn`) → its help text, one line."""
    monkeypatch.setenv("COLUMNS", "240")  # one option per line or two, no wrapped flags
    with pytest.raises(SystemExit) as info:
        main([command, *argv, "--help"])
    assert info.value.code == 0
    options: dict[str, str] = {}
    current = None
    for line in capsys.readouterr().out.splitlines():
        body = line.strip("│").rstrip()  # UTF-8 boxes, or plain text where stdout is not UTF-8
        inner = body.strip()
        if not inner or set(inner) <= set("─-") or inner[0] in "╭╰":
            current = None  # a group's edge, header rule or end
        elif inner.startswith("-") and len(body) - len(body.lstrip()) < 4:  # flags, not wrapped
            head, _, text = inner.partition("  ")
            current = head.strip()
            options[current] = text.strip()
        elif current is not None:
            options[current] = f"{options[current]} {inner}".strip()
    return options


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_option_shows_its_default(command, capsys, monkeypatch):
    if command in OWN_ARGV:
        options = own_argv_help(command, capsys, monkeypatch)
        assert len(options) > 10, options  # the parse found them
        missing = [h for h, text in options.items() if "default" not in text and h != "-h, --help"]
        assert not missing, f"uavctl {command}: options without a default in --help: {missing}"
        return
    sub = _subparsers()[command]
    fmt = DefaultsHelpFormatter(prog=f"uavctl {command}")
    missing = []
    for action in sub._actions:
        if not action.option_strings or isinstance(action, argparse._HelpAction):
            continue
        if action.nargs == 0 and not isinstance(action, argparse.BooleanOptionalAction):
            continue  # an on/off flag: off unless given
        if action.required:
            continue
        help_text = fmt._get_help_string(action) or ""
        if "default" not in help_text:
            missing.append(action.option_strings[0])
    assert not missing, f"uavctl {command}: options without a default in --help: {missing}"


@pytest.mark.parametrize(
    ("command", "text"),
    [
        ("run", "Hz of wall-clock time (default: 20.0)"),
        ("run", "first HEARTBEAT (default: 15.0)"),
        ("export", "(default: safetensors)"),
        ("eval", "local"),
    ],
)
def test_help_texts(command, text, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    assert text in " ".join(capsys.readouterr().out.split())


def test_one_vocabulary_across_subcommands(capsys, monkeypatch):
    subs = _subparsers()
    flags = {name: {s for a in p._actions for s in a.option_strings} for name, p in subs.items()}
    for name in OWN_ARGV:  # tyro's --help: `--out DIR` → "--out"
        options = own_argv_help(name, capsys, monkeypatch)
        flags[name] = {f.split()[0] for head in options for f in head.split(", ")}
        assert "(default: a fresh" in options["--out DIR"], f"{name}: --out has a default"
    for name in ("eval", "run", "demo", "replay", "reproduce", "export", "train", "sweep"):
        assert "--out" in flags[name], name  # every command that writes a result
        if name in OWN_ARGV:
            continue
        out = next(a for a in subs[name]._actions if "--out" in a.option_strings)
        assert not out.required, f"{name}: --out has a default (a fresh folder)"
    for name in ("eval", "run", "reproduce"):
        assert "--seed" in flags[name], name
    for name in ("eval", "run", "demo", "reproduce", "train"):
        assert "--scenario" in flags[name] and "--instants" in flags[name], name
    # the old spelling still works
    ns = build_parser().parse_args(["reproduce", "--seeds", "1", "2"])
    assert ns.seeds == [1, 2]


# --- 15.1: shipped data by name, from any folder --------------------------------------------------


def test_shipped_data_by_name_from_any_folder(empty_cwd, capsys):
    from uavctl.policy import load_bundle
    from uavctl.resources import resolve_policy, resolve_scenario, shipped_policies
    from uavctl.scenario import load_scenario

    assert load_scenario("paper").n_uavs == 4
    assert resolve_scenario("paper.toml") == resolve_scenario("paper")
    assert {"paper-dqn", "dqn-grid"} <= set(shipped_policies())
    assert load_bundle("paper-dqn", n_uavs=4).path == resolve_policy("paper-dqn")
    assert main(["scenarios"]) == 0
    listed = capsys.readouterr().out
    for name in ("paper", "small", "large", "stadium", "commuter"):
        assert name in listed
    assert main(["policies"]) == 0
    assert "paper-dqn" in capsys.readouterr().out
    assert list(empty_cwd.iterdir()) == []


def test_reference_cache_is_not_in_the_working_folder(empty_cwd):
    from uavctl.resources import cache_dir
    from uavctl.train import reference

    assert reference.CACHE_DIR.is_absolute() and cache_dir() == reference.CACHE_DIR
    assert not str(reference.CACHE_DIR).startswith(str(empty_cwd))


def test_run_takes_a_shipped_scenario_by_name_from_any_folder(empty_cwd, capsys):
    """`uavctl run --scenario paper` outside the checkout reaches the vehicles (here none answer
    on real UDP ports) instead of looking for a file named `paper`."""
    from uavctl.simlaunch import free_consecutive_udp_ports

    base = free_consecutive_udp_ports(4)
    argv = ["run", "--scenario", "paper", "--heartbeat-timeout-s", "0.3", "--no-live"]
    argv += ["--out", "r", "--instants", "1"]
    for k in range(4):
        argv += ["--vehicle", f"udpin:127.0.0.1:{base + k}"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "no HEARTBEAT from vehicle at udpin:127.0.0.1:" in err, err
    assert "No such file" not in err
