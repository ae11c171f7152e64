"""`uavctl reproduce` on a shortened horizon writes every figure, Table I and the report."""

from __future__ import annotations

import json
from pathlib import Path

from uavctl.cli import main as cli_main
from uavctl.reproduce import (
    DEFAULT_BUNDLES,
    FIG3,
    FIG4,
    FIG5,
    REPORT_MD,
    RESULTS_JSON,
    TABLE1_CSV,
    TABLE1_MD,
)
from uavctl.resources import shipped_policies

INSTANTS = 2  # the exhaustive search takes ~1 s a decision on the paper scenario


def test_reproduce_short_horizon_writes_every_figure_and_the_report(tmp_path: Path) -> None:
    # the bundles ship with uavctl (found by name from any working folder): never a skip
    assert set(DEFAULT_BUNDLES) <= set(shipped_policies()), shipped_policies()
    out = tmp_path / "repro"
    assert (
        cli_main(["reproduce", "--instants", str(INSTANTS), "--out", str(out), "--no-progress"])
        == 0
    )
    for name in (FIG3, FIG4, FIG5, TABLE1_MD, TABLE1_CSV, RESULTS_JSON, REPORT_MD):
        assert (out / name).stat().st_size > 0, name
    assert (out / "eval" / "seed_2" / "sum_rate.csv").exists()  # paper.toml's walk seed
    report = (out / REPORT_MD).read_text()
    for fig in (FIG3, FIG4, FIG5):
        assert f"]({fig})" in report
    assert f"Horizon: {INSTANTS} instants (**shortened**" in report
    assert "Intel Core i5-4430" in report and "| 4117 |" in report and "| 210 |" in report
    results = json.loads((out / RESULTS_JSON).read_text())
    methods = [r["method"] for r in results["table1"]]
    assert methods == ["dqn:paper-dqn", "dqn:dqn-grid", "exhaustive", "kmeans", "fixed"]
    machine = results["machine"]
    assert machine["cpu_count"] >= 1 and machine["platform"]
    assert machine["cpu_model"] and machine["cpu_model"] in report
    exhaustive = next(r for r in results["table1"] if r["method"] == "exhaustive")
    assert exhaustive["ratio_to_exhaustive"] == 1.0 and exhaustive["paper_ms"] == 4117.0
