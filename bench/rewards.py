"""The controller's per-UAV rewards (`sequential_rewards`) against scoring every stage afresh.

    python bench/rewards.py [--scenarios paper large huge] [--repeat 3]

One UE snapshot, random UAV positions and one move each, Rayleigh fading; CPU time of the
incremental link tables (`LinkTables.move_uav`, one column per stage) and of the reference
(`sequential_rewards_reference`: M + 1 configurations scored from scratch), measured side by side,
best of `--repeat`, and whether the sum rates are bit-identical.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from uavctl.netmodel.mobility import MOVES
from uavctl.netmodel.reward import sequential_rewards, sequential_rewards_reference
from uavctl.scenario import load_scenario


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", nargs="+", default=["paper", "large", "huge"])
    p.add_argument("--repeat", type=int, default=3, help="best of N (default: 3)")
    a = p.parse_args()
    print("scenario  UAVs    UEs  incremental ms  fresh ms  ratio  identical")
    for name in a.scenarios:
        sc = load_scenario(name)
        net = sc.network()
        rng = np.random.default_rng(1)
        m = sc.n_uavs
        area = [sc.width_m, sc.height_m]
        ue = rng.uniform(0, area, (sc.n_ues, 2))
        before = rng.uniform(0, area, (m, 2))
        after = before + MOVES[rng.integers(0, 5, m)] * sc.uav_step_m
        fading = rng.exponential(1.0, (sc.n_ues, m + net.n_gbs))
        new_s, old_s = [], []
        for _ in range(a.repeat):  # alternate, so load changes hit both alike
            t0 = time.process_time()
            _, new = sequential_rewards(net, ue, before, after, fading)
            new_s.append(time.process_time() - t0)
            t0 = time.process_time()
            _, old = sequential_rewards_reference(net, ue, before, after, fading)
            old_s.append(time.process_time() - t0)
        print(
            f"{name:8s} {m:5d} {sc.n_ues:6d} {1e3 * min(new_s):15.1f} {1e3 * min(old_s):9.1f} "
            f"{min(old_s) / min(new_s):6.1f}  {bool(np.array_equal(new, old))}"
        )


if __name__ == "__main__":
    main()
