"""Scale-out: `eval --workers` equals serial, the torch evaluator equals numpy (sweeps:
tests/test_sweep_tune.py).

The Ray tests need the `ray` extra (`pip install 'uavctl[ray]'`); they share one local Ray
with 2 CPUs (start-up ~5–10 s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uavctl.netmodel import torch_eval
from uavctl.netmodel.network import CandidateScorer, fading_gains, sum_rate_batch
from uavctl.planners import planning_context
from uavctl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray", reason="ray not installed: pip install 'uavctl[ray]'")
    from uavctl.distributed import init_ray

    init_ray(num_cpus=2)
    yield ray
    ray.shutdown()


@pytest.mark.parametrize("spectrum", ["shared", "split"])
def test_torch_sum_rate_batch_matches_numpy(spectrum: str) -> None:
    import dataclasses

    s = load_scenario(ROOT / "scenarios/paper.toml")
    net = s.network()
    net = dataclasses.replace(net, radio=dataclasses.replace(net.radio, spectrum=spectrum))
    ue = s.ue_trajectory(3)[1]
    rng = np.random.default_rng(0)
    batch = rng.uniform(0, 5000, (64, 4, 2))
    h = fading_gains(1, 1, len(ue), 4 + net.n_gbs)
    for fading in (None, h):
        want = sum_rate_batch(net, ue, batch, fading)
        got = torch_eval.sum_rate_batch(net, ue, batch, fading, device="cpu")
        np.testing.assert_allclose(got, want, rtol=1e-11)
    with_h = np.concatenate([batch, rng.uniform(100, 300, (64, 4, 1))], axis=-1)
    np.testing.assert_allclose(
        torch_eval.sum_rate_batch(net, ue, with_h, device="cpu"),
        sum_rate_batch(net, ue, with_h),
        rtol=1e-11,
    )


def test_torch_scorer_and_exhaustive_match_numpy() -> None:
    from uavctl.planners.exhaustive import best_combination

    s = load_scenario(ROOT / "scenarios/small.toml")
    ctx = planning_context(s)
    ue = s.ue_trajectory(4)[2]
    scorer = CandidateScorer(ctx.network, ue, ctx.grid_candidates_xy_m())
    tscorer = torch_eval.TorchCandidateScorer(scorer, device="cpu")
    rows = np.random.default_rng(1).integers(0, scorer.n_candidates, (500, 2))
    np.testing.assert_allclose(tscorer.score(rows), scorer._score_numpy(rows), rtol=1e-12)
    idx_np, bps_np = best_combination(scorer, 2, backend="numpy")
    idx_t, bps_t = best_combination(scorer, 2, backend="torch")
    np.testing.assert_array_equal(idx_t, idx_np)
    assert bps_t == pytest.approx(bps_np, rel=1e-12)


def test_local_search_reaches_optimum_on_small() -> None:
    from uavctl.planners.exhaustive import best_combination, best_local_search

    s = load_scenario(ROOT / "scenarios/small.toml")
    ctx = planning_context(s)
    ue = s.ue_trajectory(4)[3]
    scorer = CandidateScorer(ctx.network, ue, ctx.grid_candidates_xy_m())
    _, best = best_combination(scorer, 2)
    local = best_local_search(scorer, 2, ue)
    assert float(scorer.score(local[None])[0]) >= best * (1 - 0.02)


def test_eval_workers_equals_serial(ray_local) -> None:
    from uavctl.distributed import run_evaluation_distributed
    from uavctl.evaluation import run_evaluation

    s = load_scenario(ROOT / "scenarios/small.toml")
    specs = ["off", "fixed", "kmeans", "exhaustive", "local"]
    serial = run_evaluation(s, specs, instants=9, seed=5, progress=False)
    par = run_evaluation_distributed(s, specs, instants=9, seed=5, workers=2)
    assert [t.label for t in par.traces] == [t.label for t in serial.traces]
    for a, b in zip(serial.traces, par.traces, strict=True):
        # exact: the same code computes every instant (only decision times differ)
        np.testing.assert_array_equal(b.sum_rate_bps, a.sum_rate_bps, err_msg=a.label)
        np.testing.assert_array_equal(b.uav_xy_m, a.uav_xy_m, err_msg=a.label)
        np.testing.assert_array_equal(b.serving_bs, a.serving_bs, err_msg=a.label)


def test_eval_cli_without_ray_says_how_to_install(monkeypatch, capsys) -> None:
    import sys

    from uavctl import distributed

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray → ImportError
    with pytest.raises(distributed.RayMissingError, match=r"pip install 'uavctl\[ray\]'"):
        distributed.require_ray()
