"""Honest bundles: `uavctl bundle verify` re-measures recorded results and refuses a mismatch."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from uavctl.policy import NetworkSpec, ObservationSpec, load_bundle, save_bundle
from uavctl.scenario import load_scenario
from uavctl.train.evaluate import record_results
from uavctl.train.export import BundleVerificationError, verify_bundle

ROOT = Path(__file__).resolve().parent.parent
SMALL = ROOT / "scenarios" / "small.toml"
SHIPPED = sorted(p.parent for p in (ROOT / "policies").glob("*/policy.json"))


def make_small_bundle(path: Path) -> Path:
    from uavctl.train.dqn import make_args

    scenario = load_scenario(SMALL)
    spec = ObservationSpec.for_scenario("xy", 1, scenario)
    net = NetworkSpec(scenario.n_uavs, spec.obs_dim, (8,))
    rng = np.random.default_rng(3)
    weights = [
        (
            rng.uniform(-0.5, 0.5, (net.n_agents, n_in, n_out)).astype(np.float32),
            rng.uniform(-0.5, 0.5, (net.n_agents, n_out)).astype(np.float32),
        )
        for n_in, n_out in net.layer_shapes()
    ]
    meta = {
        "preset": "paper",
        "step_m": scenario.uav_step_m,
        "scenario": {
            "name": scenario.name,
            "content_hash": scenario.content_hash,
            "path": str(SMALL),
        },
        "initial_uav_xy_m": [[700.0, 700.0], [800.0, 700.0]],
        "training": asdict(make_args("paper")),
    }
    return save_bundle(path, net, spec, weights, meta)


@pytest.fixture(scope="module")
def measured_bundle(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("verify")
    bundle = make_small_bundle(tmp / "b")
    record_results(bundle, [1, 2], 30, "exhaustive", window=10, cache_dir=tmp / "cache")
    return bundle, tmp / "cache"


def _edit(bundle: Path, dest: Path, change) -> Path:
    import shutil

    shutil.copytree(bundle, dest)
    doc = json.loads((dest / "policy.json").read_text())
    change(doc["results"])
    (dest / "policy.json").write_text(json.dumps(doc, indent=2))
    return dest


def test_measured_results_verify(measured_bundle) -> None:
    bundle, cache = measured_bundle
    results = json.loads((bundle / "policy.json").read_text())["results"]
    assert results["reference"] == "exhaustive" and results["instants"] == 30
    assert results["command"][:3] == ["uavctl", "bundle", "measure"]
    assert len(results["window_ratios_to_exhaustive"]) == 3
    mismatches, checked = verify_bundle(bundle, cache_dir=cache, use_stored=())
    assert mismatches == [] and checked > 20
    mismatches, checked = verify_bundle(bundle, cache_dir=cache, quick=True)
    assert mismatches == [] and checked > 10


def test_edited_results_fail_verification(measured_bundle, tmp_path) -> None:
    bundle, cache = measured_bundle

    def bump_rate(r):
        r["mean_sum_rate_bps_per_seed"][1] *= 1.01

    def bump_baseline(r):
        r["baselines"]["kmeans"]["ratio_to_exhaustive"] += 0.01

    def bump_window(r):
        r["window_ratios_to_exhaustive"][2]["ratio"] = 1.5

    for k, (change, field) in enumerate(
        [
            (bump_rate, "results.mean_sum_rate_bps_per_seed[1]"),
            (bump_baseline, "results.baselines.kmeans.ratio_to_exhaustive"),
            (bump_window, "results.window_ratios_to_exhaustive[2].ratio"),
        ]
    ):
        edited = _edit(bundle, tmp_path / f"e{k}", change)
        mismatches, _ = verify_bundle(edited, cache_dir=cache, use_stored=())
        assert [m[0] for m in mismatches] == [field]
        if k < 2:  # a rate, or a ratio of recorded rates: the quick check catches it too
            quick, _ = verify_bundle(edited, cache_dir=cache, quick=True)
            assert [m[0] for m in quick] == [field]
    # the command line exits 1 and names the field and both values
    proc = subprocess.run(
        [sys.executable, "-m", "uavctl", "bundle", "verify", str(tmp_path / "e0"),
         "--cache-dir", str(cache)],
        capture_output=True, text=True, cwd=ROOT, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 1, proc.stdout + proc.stderr
    doc = json.loads((tmp_path / "e0" / "policy.json").read_text())
    recorded = doc["results"]["mean_sum_rate_bps_per_seed"][1]
    assert "results.mean_sum_rate_bps_per_seed[1]" in proc.stdout
    assert f"recorded {recorded:.10g}" in proc.stdout
    assert f"measured {recorded / 1.01:.10g}" in proc.stdout
    assert "uavctl bundle measure" in proc.stdout


def test_nothing_recorded_or_changed_scenario_is_refused(measured_bundle, tmp_path) -> None:
    bundle, cache = measured_bundle
    empty = _edit(bundle, tmp_path / "empty", lambda r: r.clear())
    with pytest.raises(BundleVerificationError, match="results: empty"):
        verify_bundle(empty, cache_dir=cache)
    moved = _edit(bundle, tmp_path / "moved", lambda r: r.update(scenario_hash="0" * 64))
    with pytest.raises(BundleVerificationError, match=r"scenario\.content_hash"):
        verify_bundle(moved, cache_dir=cache)


@pytest.mark.parametrize("bundle", SHIPPED, ids=[p.name for p in SHIPPED])
def test_every_shipped_bundle_verifies(bundle: Path, tmp_path: Path) -> None:
    """Each shipped bundle's results reproduce: its own traces and fixed re-run over the whole
    recorded protocol (walks, T), every ratio against the recorded rates it divides by, the
    baselines' recorded rates and the window ratios against the shipped traces."""
    mismatches, checked = verify_bundle(bundle, cache_dir=tmp_path, quick=True)
    assert mismatches == [], mismatches[:5]
    assert checked > 10


def _edit_kmeans(results: dict) -> None:
    """K-means' recorded rates scaled by 0.8 and the ratios to it made to agree."""
    km = results["baselines"]["kmeans"]
    km["mean_sum_rate_bps_per_seed"] = [x * 0.8 for x in km["mean_sum_rate_bps_per_seed"]]
    results["ratio_to_kmeans_per_seed"] = [x / 0.8 for x in results["ratio_to_kmeans_per_seed"]]
    results["ratio_to_kmeans"] /= 0.8


QUICK_EDITS = {
    "ratio-to-exhaustive": lambda r: r.update(ratio_to_exhaustive=9.99),
    "ratio-to-exhaustive-walk-2": lambda r: r["ratio_to_exhaustive_per_seed"].__setitem__(
        1, r["ratio_to_exhaustive_per_seed"][1] * 1.01
    ),
    "worst-window": lambda r: r.update(min_window_ratio_to_exhaustive=9.99),
    "a-window-of-walk-1": lambda r: r["window_ratios_to_exhaustive_per_seed"][0][3].update(
        ratio=r["window_ratios_to_exhaustive_per_seed"][0][3]["ratio"] * 1.01
    ),
    "exhaustive-rate-walk-1": lambda r: r["baselines"]["exhaustive"][
        "mean_sum_rate_bps_per_seed"
    ].__setitem__(0, r["baselines"]["exhaustive"]["mean_sum_rate_bps_per_seed"][0] * 2),
    "kmeans-rates-and-ratios": _edit_kmeans,
}


@pytest.mark.parametrize("edit", QUICK_EDITS, ids=list(QUICK_EDITS))
def test_quick_verification_catches_edited_reference_figures(edit: str, tmp_path: Path) -> None:
    """A shipped bundle's figures against a reference taken every 5th instant (ratios, windows)
    and its baselines' rates are checked by the quick verification too: each edit is caught."""
    import shutil

    bundle = tmp_path / "b"
    shutil.copytree(ROOT / "policies" / "dqn-motion", bundle)
    doc = json.loads((bundle / "policy.json").read_text())
    assert doc["results"]["reference_stride"] == 5  # the case the quick check used to skip
    QUICK_EDITS[edit](doc["results"])
    (bundle / "policy.json").write_text(json.dumps(doc))
    mismatches, _ = verify_bundle(bundle, cache_dir=tmp_path, quick=True)
    assert mismatches, f"{edit}: not caught"


def test_shipped_reference_traces_reproduce() -> None:
    """The stored traces verification relies on are what the code measures (first instants:
    k-means has no history; the grid search's history starts at instant 0)."""
    from uavctl.planners.reference_trace import STORED_DIR, measure_planner_trace

    stored = sorted(STORED_DIR.glob("trace_*.json"))
    assert stored, "no shipped traces"
    checked = set()
    for path in stored:
        doc = json.loads(path.read_text())
        key = (doc["planner"], doc["scenario_hash"])
        if key in checked:
            continue
        scenario = load_scenario(ROOT / doc["command"][4])
        assert scenario.content_hash == doc["scenario_hash"]
        prefix = measure_planner_trace(doc["planner"], scenario, doc["seed"], 12)
        np.testing.assert_allclose(prefix, doc["sum_rate_bps"][:12], rtol=1e-9)
        checked.add(key)


def test_learned_bundle_records_its_own_results_not_the_parents(tmp_path: Path) -> None:
    from uavctl.train.online import LearnSettings, OnlineLearner

    parent = load_bundle(ROOT / "policies" / "paper-dqn")
    assert parent.metadata["results"]  # the parent has measured results
    learner = OnlineLearner(
        parent, LearnSettings.from_bundle(parent), tmp_path / "b", tmp_path, command=["x", "y"]
    )
    try:
        obs = np.zeros((4, 2), np.float32)
        learner.add_transitions(0, obs, np.zeros(4), np.ones(4), obs, np.ones(4, bool))
        out = learner.save(1, final=True)
    finally:
        learner.close()
    meta = load_bundle(out, n_uavs=4).metadata
    assert not meta.get("results")  # nothing measured on these weights yet
    for inherited in ("command", "export_command", "training_progress"):
        assert meta.get(inherited) in (None, [], {}, ["x", "y"]), inherited
    assert meta["provenance"]["command"] == ["x", "y"]
    assert meta["provenance"]["parent"]["policy_json_sha256"]
    with pytest.raises(BundleVerificationError, match="results: empty"):
        verify_bundle(out)


def test_shipped_exhaustive_traces_reproduce_where_sampled() -> None:
    """The stored exhaustive traces are the exhaustive's: re-run at three of their instants."""
    from uavctl.evaluation import score_positions
    from uavctl.planners import make_planner, planning_context
    from uavctl.planners.reference_trace import STORED_DIR, canonical

    stored = sorted(STORED_DIR.glob("exhaustive_*.json"))
    assert stored
    for path in stored:
        doc = json.loads(path.read_text())
        scenario = next(
            s for s in map(load_scenario, sorted((ROOT / "scenarios").rglob("*.toml")))
            if s.content_hash == doc["scenario_hash"]
        )  # fmt: skip
        walk = scenario.ue_trajectory(doc["instants"], doc["walk_seed"])
        planner = make_planner("exhaustive", planning_context(scenario), scenario)
        for t in (0, doc["instants"] // 2, doc["instants"] - 1):
            uav = canonical(planner.plan(walk[t], np.zeros((scenario.n_uavs, 2)), t))
            rate, _ = score_positions(
                scenario.network(), walk[t], uav, t, doc["fading_seed"], scenario.fading
            )
            assert rate == pytest.approx(doc["sum_rate_bps"][t], rel=1e-9)
