"""The compiled training-path kernels against their numpy references, side by side in one run.

    PYTHONPATH=$PWD .venv/bin/python bench/fast_paths.py [--repeats 5]

Times, alternately (so both see the same machine load), on the paper scenario with the training
batch (8 envs, 500 UEs, 4 UAVs): one UE walk of T = 500 (`RandomWalkMobility.trajectory` vs
`trajectory_reference`), one moved UAV column and a full table (`uav_links` vs
`uav_links_reference`), and the association/SINR pass (`association_sinr` vs
`association_sinr_reference`); prints the median ms of each and the ratio, and checks that the
outputs are bit-identical.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def _time(fn: Callable[[], Any], n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--repeats", type=int, default=5)
    ns = p.parse_args()

    from uavctl.netmodel import links
    from uavctl.netmodel._kernels import HAVE_NUMBA
    from uavctl.scenario import load_scenario

    if not HAVE_NUMBA:
        raise SystemExit("numba is not installed: there are no compiled paths to time")
    sc = load_scenario("scenarios/paper.toml")
    net, radio = sc.network(), sc.network().radio
    mob = sc.mobility(sc.instants)
    rng = np.random.default_rng(0)
    ue = sc.ue_trajectory(50)[rng.integers(0, 50, 8)]
    uav = rng.uniform(0.0, 5000.0, (8, sc.n_uavs, 2))
    height = np.full((8, sc.n_uavs), net.uav_height_m)
    lt = links.LinkTables.build(net, ue, uav)
    tables = (lt.uav_dist_m, lt.uav_rx_mw, lt.uav_eligible, lt.gbs_dist_m, lt.gbs_rx_mw)

    def walk(ref: bool) -> np.ndarray:
        g = np.random.default_rng([2, 0x3A1C])
        f = mob.trajectory_reference if ref else mob.trajectory
        return f(sc.seeds.ue_init, g)

    cases: dict[str, tuple[Callable[[bool], Any], int]] = {
        "walk_T500": (walk, 2),
        "uav_links_one_column": (
            lambda ref: (links.uav_links_reference if ref else links.uav_links)(
                radio, ue, uav[:, :1], height[:, :1], links.NUMPY
            ),
            200,
        ),
        "uav_links_all_columns": (
            lambda ref: (links.uav_links_reference if ref else links.uav_links)(
                radio, ue, uav, height, links.NUMPY
            ),
            100,
        ),
        "association_sinr": (
            lambda ref: (links.association_sinr_reference if ref else links.association_sinr)(
                radio, *tables
            ),
            200,
        ),
    }
    report: dict[str, Any] = {}
    for name, (fn, n) in cases.items():
        fast_out, ref_out = fn(False), fn(True)  # warm-up (numba's cached compile) and check
        fast_t = fast_out if isinstance(fast_out, tuple) else (fast_out,)
        ref_t = ref_out if isinstance(ref_out, tuple) else (ref_out,)
        same = all(a.tobytes() == b.tobytes() for a, b in zip(fast_t, ref_t, strict=True))
        fast_s, ref_s = [], []
        for _ in range(ns.repeats):
            fast_s.append(_time(lambda fn=fn: fn(False), n))
            ref_s.append(_time(lambda fn=fn: fn(True), n))
        f, r = statistics.median(fast_s), statistics.median(ref_s)
        report[name] = {"compiled_ms": 1e3 * f, "reference_ms": 1e3 * r, "speedup": r / f,
                        "bit_identical": same}  # fmt: skip
        print(name, report[name], flush=True)
    print(json.dumps(report, indent=1))
    return 0 if all(v["bit_identical"] for v in report.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
