"""Ablation: a bundle's UAVs deciding one after another within an instant, each seeing the moves
of the UAVs before it, against the same bundle deciding all at once (as it was trained).

    python bench/dqn_sequential.py [--policy policies/dqn-gain-guard] [--seeds 4 5 6]

Registers `dqn-seq:PATH` for this run only (UAV j's observation, move gains included, is encoded
with UAVs 0..j-1 already at their new positions; the environment applies moves in that order
too) and runs `uavctl.train.evaluate` on scenarios/paper.toml, T = 500, the grid exhaustive at
every 5th instant, both planners side by side. Extra arguments go to the evaluation.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from uavctl.planners.dqn import DQNPlanner
from uavctl.planners.registry import register_planner


@register_planner(
    "dqn-seq",
    "a policy bundle, its UAVs deciding one after another (bench/dqn_sequential.py only)",
    argument="NAME|DIR",
    argument_required=True,
)
class SequentialDQNPlanner(DQNPlanner):
    name = "dqn-seq"

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        current = np.asarray(uav_xy_m, dtype=np.float64)[:, :2].copy()
        actions = np.zeros(len(current), np.int64)
        for j in range(len(current)):
            # M encodings an instant instead of one: M times the decision cost
            action = int(self.bundle.act(self.observation(current, ue_xy_m, instant))[j])
            actions[j] = action
            current[j] = self.context.clamp_to_area(current[j : j + 1] + self._moves_m[action])[0]
        self._last_actions = actions
        return current


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="policies/dqn-gain-guard")
    parser.add_argument("--seeds", type=int, nargs="+", default=[4, 5, 6])
    args, rest = parser.parse_known_args()
    from uavctl.train.evaluate import main as evaluate

    return evaluate(
        [
            "--scenario", "scenarios/paper.toml", "--seeds", *map(str, args.seeds),
            "--exhaustive", "--reference-stride", "5",
            "--planner", f"dqn-seq:{args.policy}", "--planner", f"dqn:{args.policy}", *rest,
        ]
    )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
