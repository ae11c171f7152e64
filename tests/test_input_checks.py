"""Input checks found by an audit: each bad input is refused before any work, in one line that
names the file or flag, the field and the value, with exit status 2 and no traceback.

1. a scenario file that is not UTF-8; 2. `planning.grid_size` without an upper bound;
3. an `--out` whose folder cannot be created (found only after the evaluation before);
4. a negative `--seed`; 5. planner arguments without an upper bound, or in non-ASCII digits;
6. radio dB/dBm fields outside any plausible range.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pytest

from uavctl.cli import main
from uavctl.planners import make_planner, planning_context
from uavctl.scenario import (
    MAX_CANDIDATE_UE_LINKS,
    MAX_GRID_SIZE,
    ScenarioError,
    load_scenario,
    parse_scenario,
)

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "scenarios/small.toml"  # T = 60 instants, 2 UAVs, 60 UEs
BASE: dict[str, Any] = tomllib.loads(SMALL.read_text(encoding="utf-8"))


def uavctl(cwd: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    """`python -m uavctl ARGV` in `cwd`, as a user runs it (a traceback would show on stderr)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "uavctl", *argv],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def assert_refused(proc: subprocess.CompletedProcess[str], *needles: str) -> str:
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, err)
    assert "Traceback" not in err, err
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def tree_with(path: tuple[str, ...], value: Any) -> dict[str, Any]:
    """small.toml's content with one field set (`("gbs", "0", "tx_dbm")`: an array index)."""
    tree = copy.deepcopy(BASE)
    node: Any = tree
    for key in path[:-1]:
        node = node[int(key)] if isinstance(node, list) else node.setdefault(key, {})
    node[path[-1]] = value
    return tree


# --- 1. a scenario file that is not UTF-8 --------------------------------------------------------


def test_scenario_not_utf8_is_refused_naming_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "binary.toml"
    bad.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ScenarioError, match=r"binary\.toml: not a UTF-8 text file"):
        load_scenario(bad)
    proc = uavctl(tmp_path, "eval", "--scenario", str(bad), "--planner", "off")
    assert_refused(proc, "--scenario", str(bad), "not a UTF-8 text file", "0xff")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["binary.toml"]  # no runs/ folder


# --- 2. planning.grid_size has an upper bound ---------------------------------------------------


def test_grid_size_upper_bound(tmp_path: Path) -> None:
    huge = tmp_path / "huge_grid.toml"
    text = SMALL.read_text(encoding="utf-8")
    huge.write_text(text.replace("grid_size = 6", "grid_size = 100000"))
    # before: `--planner off` allocated ~74 GiB for the 10¹⁰ candidates
    proc = uavctl(tmp_path, "eval", "--scenario", str(huge), "--planner", "off")
    assert_refused(proc, str(huge), "planning.grid_size = 100000", f"must be ≤ {MAX_GRID_SIZE}")
    assert parse_scenario(tree_with(("planning", "grid_size"), MAX_GRID_SIZE)).grid_size == 100
    with pytest.raises(ScenarioError, match=f"grid_size = {MAX_GRID_SIZE + 1}: must be ≤"):
        parse_scenario(tree_with(("planning", "grid_size"), MAX_GRID_SIZE + 1))
    # the bound leaves every shipped scenario loadable
    shipped = sorted((ROOT / "scenarios").rglob("*.toml"))
    assert len(shipped) >= 10
    for path in shipped:
        assert load_scenario(path).grid_size <= MAX_GRID_SIZE


def test_grid_times_ues_is_bounded(tmp_path: Path) -> None:
    # before: a 60×60 grid over 20 000 UEs took 4.8 GB and 100 s before the first instant, and
    # 100×100 over 1e6 UEs tried ~660 GB: the product of two fields, each within its own range
    tree = tree_with(("planning", "grid_size"), 100)
    tree["ues"]["count"] = MAX_CANDIDATE_UE_LINKS // 10_000 + 1
    with pytest.raises(
        ScenarioError, match=r"planning\.grid_size = 100: 10000 candidates × 5001 UEs"
    ):
        parse_scenario(tree)
    tree["ues"]["count"] = MAX_CANDIDATE_UE_LINKS // 10_000  # at the bound: loads
    assert parse_scenario(tree).grid_size == 100
    big = tmp_path / "big.toml"
    text = SMALL.read_text(encoding="utf-8").replace("grid_size = 6", "grid_size = 100")
    big.write_text(text.replace("count = 60", "count = 1000000"))
    assert "count = 1000000" in big.read_text()
    proc = uavctl(tmp_path, "eval", "--scenario", str(big), "--planner", "off")
    assert_refused(proc, str(big), "planning.grid_size = 100", "ues.count")


# --- 3. an --out whose folder cannot be created is refused before the work ------------------------


def _bad_out_parents(tmp_path: Path) -> list[Path]:
    afile = tmp_path / "afile"
    afile.write_text("x")
    paths = [afile / "out", afile / "deeper" / "out"]  # a parent that is a file
    if Path("/proc").is_dir():  # root may write anywhere by the mode bits; /proc refuses anyway
        paths.append(Path("/proc/uavctl-nope"))
    return paths


def test_unusable_out_is_refused_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import uavctl.evaluation

    def forbidden(*_a: object, **_k: object) -> None:
        raise AssertionError("the evaluation ran before --out was checked")

    monkeypatch.setattr(uavctl.evaluation, "run_evaluation", forbidden)
    monkeypatch.chdir(tmp_path)
    for out in _bad_out_parents(tmp_path):
        before = sorted(tmp_path.rglob("*"))
        code = main(["eval", "--scenario", str(SMALL), "--planner", "off", "--out", str(out)])
        err = capsys.readouterr().err.strip()
        assert code == 2, (out, err)
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert f"--out {out}:" in err, err
        assert sorted(tmp_path.rglob("*")) == before, "a refused --out left something behind"
        assert not out.exists()
    # the probe leaves an empty folder empty, and an existing result is still refused
    empty = tmp_path / "empty"
    empty.mkdir()
    from uavctl.io import OutputExistsError, check_output_dir

    assert check_output_dir(empty) == empty and not any(empty.iterdir())
    (empty / "summary.json").write_text("{}")
    with pytest.raises(OutputExistsError, match="already holds 1 entry"):
        check_output_dir(empty)


# --- 4. a negative --seed is refused when the arguments are read --------------------------------


def test_negative_seed_refused_while_parsing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    proc = uavctl(tmp_path, "eval", "--scenario", str(SMALL), "--planner", "off", "--seed", "-1")
    assert_refused(proc, "uavctl eval: --seed -1: must be ≥ 0")
    assert not (tmp_path / "runs").exists()
    # the other commands of the same flag: refused too, before their own checks
    for argv, needle in (
        (["reproduce", "--seed", "1", "-2"], "uavctl reproduce: --seed -2"),
        (["reproduce", "--seeds", "-3"], "uavctl reproduce: --seeds -3"),
        (["run", "--seed", "-4"], "uavctl run: --seed -4"),
    ):
        with pytest.raises(SystemExit) as info:
            main(argv)
        err = capsys.readouterr().err.strip()
        assert info.value.code == 2 and len(err.splitlines()) == 1 and needle in err, err
    # good seeds still parse as before
    from uavctl.cli import build_parser

    assert build_parser().parse_args(["eval", "--seed", "0"]).seed == 0
    assert build_parser().parse_args(["reproduce", "--seeds", "1", "2"]).seeds == [1, 2]
    run = build_parser().parse_args(["run", "--vehicle", "udpin:127.0.0.1:14540", "--seed", "7"])
    assert run.seed == 7


# --- 5. planner arguments: ASCII digits, an upper bound ----------------------------------------


def test_planner_arguments_bounded_and_ascii(tmp_path: Path) -> None:
    scenario = load_scenario(SMALL)
    context = planning_context(scenario)
    refused = {
        "kmeans:99999999": "INITS must be an integer in 1 … 100",
        "kmeans-fast:101": "INITS must be an integer in 1 … 100",
        "kmeans:" + "9" * 5000: "INITS must be an integer in 1 … 100",  # int() refuses 4300+
        "kmeans:²": "INITS must be an integer in 1 … 100",  # str.isdigit() says yes to '²'
        "kmeans:٣": "INITS must be an integer in 1 … 100",  # Arabic-Indic 3: int() reads it
        "kmeans:0": "INITS must be an integer in 1 … 100",
        "predictive:999999": "H must be an integer in 1 … 60, the scenario's T = 60",
        "predictive:61": "H must be an integer in 1 … 60",
        "predictive:²": "H must be an integer in 1 … 60",
        "route-oracle:²": "passes must be an integer in 1 … 20",
        "route-oracle:2,٣": "the anchor period must be an integer ≥ 0",
    }
    for spec, needle in refused.items():
        with pytest.raises(ValueError, match=needle) as info:
            make_planner(spec, context, scenario)
        assert str(info.value).startswith(f"{spec}: "), info.value
    assert make_planner("kmeans:100", context, scenario).restarts == 100  # type: ignore[attr-defined]
    assert make_planner("predictive:60", context, scenario).horizon == 60  # type: ignore[attr-defined]
    proc = uavctl(tmp_path, "eval", "--scenario", str(SMALL), "--planner", "kmeans:²")
    err = assert_refused(proc, "--planner kmeans:²: INITS must be an integer in 1 … 100")
    assert "invalid literal" not in err


# --- 6. radio dB/dBm fields in a plausible range ------------------------------------------------


@pytest.mark.parametrize(
    ("path", "value", "shown", "bounds"),
    [
        (("channel", "noise_dbm_per_hz"), 1e308, "1e+308", "[-220, -100] dBm/Hz"),
        (("channel", "noise_dbm_per_hz"), -50.0, "-50.0", "[-220, -100] dBm/Hz"),
        (("channel", "pl_max_db"), -1.0, "-1.0", "[0, 300] dB"),
        (("channel", "pl_max_db"), 1e6, "1000000.0", "[0, 300] dB"),
        (("channel", "ground_eta_db"), 400.0, "400.0", "[0, 300] dB"),
        (("uavs", "tx_dbm"), 1000.0, "1000.0", "[-30, 60] dBm"),
        (("gbs", "0", "tx_dbm"), -100.0, "-100.0", "[-30, 60] dBm"),
        (("channel", "carrier_hz"), 1e308, "1e+308", "[1e+07, 3e+11] Hz"),
        (("channel", "bandwidth_hz"), 1e15, "1000000000000000.0", "[1000, 1e+10] Hz"),
    ],
)
def test_radio_fields_in_a_plausible_range(
    path: tuple[str, ...], value: float, shown: str, bounds: str
) -> None:
    field = ".".join(path).replace(".0.", "[0].")
    with pytest.raises(ScenarioError) as info:
        parse_scenario(tree_with(path, value), source="x.toml")
    message = str(info.value)
    assert message.startswith(f"x.toml: {field} = {shown}: must be in {bounds}"), message


def test_custom_a2g_excess_losses_in_range() -> None:
    tree = tree_with(("channel", "a2g"), "custom")
    tree["channel"]["a2g_custom"] = {"a": 9.61, "b": 0.43, "eta_los_db": -5.0, "eta_nlos_db": 20}
    expected = r"channel\.a2g_custom\.eta_los_db = -5\.0: must be in \[0, 300\] dB"
    with pytest.raises(ScenarioError, match=expected):
        parse_scenario(tree)
    tree["channel"]["a2g_custom"]["eta_los_db"] = 0.1  # the paper's
    assert parse_scenario(tree).radio.a2g.eta_los_db == 0.1
