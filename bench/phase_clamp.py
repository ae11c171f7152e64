"""Is the end-of-horizon loss the phase input? (docs/dqn.md, "The other windows the guard
loses".) Runs a bundle with the encoder's instant phase held at its value for instant CLAMP from
then on (the encoder's `_phase` patched in this process only), and reports the ratio to the grid
exhaustive over its every 5th instant (cached), full horizon and per 50-instant window.

    python bench/phase_clamp.py --seeds 4 5 6 --clamp 499 449 400 300
"""

from __future__ import annotations

import argparse

import numpy as np

from uavctl.policy import observation
from uavctl.scenario import load_scenario
from uavctl.train.evaluate import compare


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="scenarios/paper.toml")
    ap.add_argument("--bundle", default="policies/dqn-gain-guard")
    ap.add_argument("--seeds", type=int, nargs="+", default=[4, 5, 6])
    ap.add_argument("--clamp", type=int, nargs="+", default=[499, 449, 400, 300])
    a = ap.parse_args(argv)
    scenario = load_scenario(a.scenario)
    original = observation._phase
    spec = f"dqn:{a.bundle}"
    for clamp in a.clamp:
        observation._phase = lambda s, t, c=clamp: original(s, np.minimum(np.asarray(t, float), c))
        try:
            r = compare(scenario, [spec], a.seeds, use_exhaustive=True, reference_stride=5)
        finally:
            observation._phase = original
        (entry,) = (v for k, v in r["planners"].items() if k.startswith("dqn:"))
        print(
            f"phase held from instant {clamp}: {entry['ratio_to_exhaustive']:.4f} of the "
            f"exhaustive; windows "
            + " ".join(f"{w['ratio']:.3f}" for w in entry["window_ratios_to_exhaustive"]),
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
