"""The `local` search (and the controller's initial placement of a large fleet) with a UAV
re-placed from the others' tables formed once (`CandidateScorer.score_appended`) against the
full rows scored as before, side by side in one run.

    PYTHONPATH=$PWD python bench/local_search.py [--scenario scenarios/large.toml]
                                                [--instants 0,50,100] [--skip-full]

Per instant of walk 1: the wall time of `best_local_search` both ways (alternated, so both see
the same load), their ratio, and whether they chose the same cells (and the sum rate ratio if
not). `--skip-full` times the new path alone (the full rows take minutes at 64 UAVs / 20 000 UEs).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from numpy.typing import ArrayLike

from uavctl.netmodel.network import CandidateScorer
from uavctl.planners import planning_context
from uavctl.planners.exhaustive import best_local_search
from uavctl.scenario import load_scenario


class FullRowScorer:
    """The scorer as the search used it before: every row [*prefix, c] built and scored whole."""

    def __init__(self, scorer: CandidateScorer) -> None:
        self.scorer = scorer
        self.n_candidates = scorer.n_candidates
        self.network = scorer.network
        self.candidates_xy_m = scorer.candidates_xy_m

    def score(self, rows: ArrayLike) -> np.ndarray:
        return self.scorer.score(rows)

    def score_appended(
        self, prefix: ArrayLike, candidates: ArrayLike, layout_uavs: int | None = None
    ) -> np.ndarray:
        pre = np.asarray(prefix, dtype=np.intp)
        cand = np.asarray(candidates, dtype=np.intp)
        rows = np.column_stack([np.tile(pre, (len(cand), 1)), cand]).astype(np.intp)
        return self.scorer.score(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="scenarios/large.toml")
    p.add_argument("--instants", default="0,50,100")
    p.add_argument("--skip-full", action="store_true")
    args = p.parse_args()
    sc = load_scenario(args.scenario)
    instants = [int(x) for x in args.instants.split(",")]
    ctx = planning_context(sc)
    traj = sc.ue_trajectory(max(instants) + 1)
    cand = ctx.grid_candidates_xy_m()
    print(
        f"{args.scenario}: {sc.n_uavs} UAVs, {traj.shape[1]} UEs, {len(cand)} grid cells; "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    warm = CandidateScorer(sc.network(), traj[0], cand)  # numba compilation, sklearn import
    best_local_search(warm, min(sc.n_uavs, 3), traj[0])
    for t in instants:
        scorer = CandidateScorer(sc.network(), traj[t], cand)
        t0 = time.perf_counter()
        new = best_local_search(scorer, sc.n_uavs, traj[t], seed=t)
        new_s = time.perf_counter() - t0
        line = f"  t = {t:3d}: score_appended {new_s:7.2f} s"
        if not args.skip_full:
            t0 = time.perf_counter()
            old = best_local_search(FullRowScorer(scorer), sc.n_uavs, traj[t], seed=t)  # type: ignore[arg-type]
            old_s = time.perf_counter() - t0
            same = np.array_equal(new, old)
            rate = scorer.score(np.stack([new, old]))
            line += f" | full rows {old_s:7.2f} s | {old_s / new_s:5.1f}x | " + (
                "same cells" if same else f"other cells, sum rate new/old {rate[0] / rate[1]:.6f}"
            )
        print(line, flush=True)
    print(f"load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
