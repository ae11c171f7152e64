"""Ablations of how a bundle's Q-values become moves, measured against the bundle as shipped
(all UAVs decide at once, greedy within its filter), side by side in one run.

    python bench/dqn_decisions.py [--policy policies/dqn-gain-guard] [--seeds 4 5 6]
                                  [--mode sequential|lookahead ...]

Registers, for this run only:
- `dqn-seq:PATH`: the UAVs decide one after another within an instant; UAV j's observation (move
  gains included) is encoded with UAVs 0..j-1 already at their new positions, the order in which
  the environment applies the moves.
- `dqn-look:PATH`: one-step lookahead with the bundle's own Q: UAV j's move a is valued
  r(a) + γ·max Q(s'_a, ·), where r(a) is the move's rate-change reward (10 × its observed gain,
  `uavctl.netmodel.reward.rate_change_reward`), s'_a the observation with UAV j moved (the others
  in place, the same UE snapshot) and γ the bundle's training γ; greedy within the filter.

Runs `uavctl.train.evaluate` on scenarios/paper.toml, T = 500, the grid exhaustive at every 5th
instant. Extra arguments go to the evaluation (e.g. `--out FILE`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

import numpy as np

from uavctl.netmodel.reward import RATE_CHANGE_CLIP
from uavctl.planners.dqn import DQNPlanner
from uavctl.planners.registry import register_planner
from uavctl.policy.action_filter import GainMargin


def _bench_planner(name: str, what: str) -> Callable[[type], type]:
    return register_planner(
        name, f"a policy bundle, {what} (bench/dqn_decisions.py only)",
        argument="NAME|DIR", argument_required=True,
    )  # fmt: skip


@_bench_planner("dqn-seq", "its UAVs deciding one after another")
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


@_bench_planner("dqn-look", "with a one-step lookahead on its own Q")
class LookaheadDQNPlanner(DQNPlanner):
    name = "dqn-look"

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        obs = self.observation(uav, ue_xy_m, instant)
        start = GainMargin.for_observation(1.0, self._spec).gain_start  # where the gains sit
        reward = RATE_CHANGE_CLIP * obs[:, start : start + 5].astype(np.float64)
        gamma = float(self.bundle.training_settings.get("gamma", 0.9))
        value = np.empty((len(uav), 5))
        for j in range(len(uav)):
            for a in range(5):  # 5·M encodings an instant
                moved = uav.copy()
                moved[j] = self.context.clamp_to_area(uav[j : j + 1] + self._moves_m[a])[0]
                q_next = self.bundle.q_values(self.observation(moved, ue_xy_m, instant))[j]
                value[j, a] = reward[j, a] + gamma * float(q_next.max())
        f = self.bundle.action_filter
        q = value.astype(np.float32)
        actions = f.choose(q, obs) if f is not None else np.argmax(q, axis=1).astype(np.int64)
        return self.apply_actions(uav, actions)


MODES = {"sequential": "dqn-seq", "lookahead": "dqn-look"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="policies/dqn-gain-guard")
    parser.add_argument("--seeds", type=int, nargs="+", default=[4, 5, 6])
    parser.add_argument("--mode", nargs="+", choices=sorted(MODES), default=sorted(MODES))
    args, rest = parser.parse_known_args()
    from uavctl.train.evaluate import main as evaluate

    planners = [f"--planner={MODES[m]}:{args.policy}" for m in args.mode]
    return evaluate(
        [
            "--scenario", "scenarios/paper.toml", "--seeds", *map(str, args.seeds),
            "--exhaustive", "--reference-stride", "5",
            *planners, "--planner", f"dqn:{args.policy}", *rest,
        ]
    )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
