"""A formation check around a bundle: when the fleet is stuck in a poor formation, fly it to a
better one, then hand back (docs/dqn.md, "Six more walks"). Not a product planner; it measures
whether the learned policy's losses on some walks are formations no single UAV's move escapes.

Every `--check-every` instants the fleet's mean-channel sum rate is compared with the sum rate
at a reference formation for this instant's UEs (`kmeans` or the grid `exhaustive`). If it is
more than THETA percent below, each UAV is assigned a position of that formation (the
assignment that minimises the largest distance, then the sum) and the fleet flies there one
step (50 m, along the axis with the longer way left) per instant, up to `--max-instants`; then
the bundle flies again. Ratios to the grid exhaustive over its every `--stride`-th instant
(cached), as `uavctl.train.evaluate` reports them.

    python bench/reform.py --seeds 4 5 6 7 8 9 10 11 12 --reference kmeans --theta-pct 5 10
"""

from __future__ import annotations

import itertools

import numpy as np
from rule_walks import Walks, parser

from uavctl.netmodel.network import sum_rate
from uavctl.planners import PlanningContext, make_planner

LAG = 6  # UE positions kept: displacement over LAG − 1 = 5 instants


def assign(uav_xy_m: np.ndarray, target_xy_m: np.ndarray) -> np.ndarray:
    """target rows permuted to the UAVs: the assignment with the least largest distance (then
    the least sum); all permutations (small fleets only)."""
    best, best_key = None, (np.inf, np.inf)
    for perm in itertools.permutations(range(len(uav_xy_m))):
        d = np.abs(uav_xy_m - target_xy_m[list(perm)]).sum(axis=1)  # steps are along an axis
        key = (float(d.max()), float(d.sum()))
        if key < best_key:
            best, best_key = list(perm), key
    assert best is not None
    return target_xy_m[best]


class Reform:
    """The bundle's planner, and a re-formation when it is THETA below the reference."""

    uses_future_walk = False

    def __init__(
        self,
        inner: object,
        reference: object,
        ctx: PlanningContext,
        theta_pct: float,
        check_every: int,
        max_instants: int,
        persist: int = 1,
        stable_m: float = np.inf,
        settled: float = np.inf,
        ue_step_m: float = 1.0,
    ) -> None:
        self.inner, self.reference = inner, reference
        self.network = ctx.network
        self.step_m = ctx.step_m
        self.theta = theta_pct / 100.0
        self.check_every, self.max_instants = check_every, max_instants
        self.persist = persist  # consecutive checks below the reference before re-forming
        self.below = 0
        # re-form only toward a formation that held still since the last check (a crowd on
        # the move is followed better by the bundle than by chasing where it is now)
        self.stable_m = stable_m
        self.previous: np.ndarray | None = None
        # ... and only while the UEs are not on their way somewhere: their mean displacement
        # from the oldest to the newest of the last LAG instants / ((LAG − 1) × one UE step) at
        # most `settled` (a walk that keeps its heading reads 1, a random walk ~0.4 at LAG = 6)
        self.settled, self.ue_step_m = settled, ue_step_m
        self.ue_history: list[np.ndarray] = []
        self.target: np.ndarray | None = None
        self.left = 0
        self.reformations: list[int] = []

    def reset(self, initial_uav_xy_m: np.ndarray) -> None:
        self.inner.reset(initial_uav_xy_m)  # type: ignore[attr-defined]
        self.reference.reset(initial_uav_xy_m)  # type: ignore[attr-defined]
        self.target, self.left, self.reformations, self.below = None, 0, [], 0
        self.previous = None
        self.ue_history = []

    def plan(self, ue_xy_m: np.ndarray, uav_xy_m: np.ndarray, instant: int) -> np.ndarray:
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        out = self.inner.plan(ue_xy_m, uav, instant)  # type: ignore[attr-defined]  # its history
        self.ue_history = [*self.ue_history[-(LAG - 1) :], np.asarray(ue_xy_m, dtype=np.float64)]
        if self.target is None and instant % self.check_every == 0:
            formation = np.asarray(
                self.reference.plan(ue_xy_m, uav, instant),  # type: ignore[attr-defined]
                dtype=np.float64,
            )[:, :2]
            now = sum_rate(self.network, ue_xy_m, uav)
            below = now < (1.0 - self.theta) * sum_rate(self.network, ue_xy_m, formation)
            if self.previous is not None and np.isfinite(self.stable_m):
                moved = np.abs(assign(self.previous, formation) - self.previous).sum(axis=1)
                below = below and float(moved.max()) <= self.stable_m
            self.previous = formation
            if np.isfinite(self.settled):
                if len(self.ue_history) < LAG:
                    below = False
                else:
                    way = np.linalg.norm(self.ue_history[-1] - self.ue_history[0], axis=1)
                    heading = float(way.mean()) / ((LAG - 1) * self.ue_step_m)
                    below = below and heading <= self.settled
            self.below = self.below + 1 if below else 0
            if self.below >= self.persist:
                self.target, self.left = assign(uav, formation), self.max_instants
                self.reformations.append(instant)
                self.below = 0
        if self.target is None:
            return np.asarray(out)
        way = self.target - uav
        axis = (np.abs(way[:, 1]) > np.abs(way[:, 0])).astype(int)
        step = np.zeros_like(uav)
        rows = np.arange(len(uav))
        step[rows, axis] = np.clip(way[rows, axis], -self.step_m, self.step_m)
        self.left -= 1
        if self.left <= 0 or np.abs(way).max() <= self.step_m:
            self.target = None
        return uav + step


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__, "policies/dqn-gain-guard")
    ap.add_argument("--reference", default="kmeans", help="planner spec of the formation")
    ap.add_argument("--theta-pct", type=float, nargs="+", default=[5.0])
    ap.add_argument("--check-every", type=int, default=10)
    ap.add_argument("--max-instants", type=int, default=60)
    ap.add_argument("--persist", type=int, nargs="+", default=[1], help="checks in a row below")
    ap.add_argument(
        "--stable-m", type=float, nargs="+", default=[np.inf],
        help="re-form only if no formation position moved more than this since the last check",
    )  # fmt: skip
    ap.add_argument(
        "--settled", type=float, nargs="+", default=[np.inf],
        help="re-form only if the UEs' mean 5-instant displacement / 5 UE steps is at most this",
    )  # fmt: skip
    a = ap.parse_args(argv)
    walks = Walks(ap, a)
    ctx, sc = walks.ctx, walks.scenario
    settings = [(1e9, 1, np.inf, np.inf)] + [
        (t, n, m, c) for t in a.theta_pct for n in a.persist for m in a.stable_m for c in a.settled
    ]
    for theta, persist, stable_m, settled in settings:
        label = (
            "bundle"
            if theta == 1e9
            else f"theta={theta:g}%,n={persist},stable={stable_m:g},settled={settled:g}"
        )
        rule = dict(theta_pct=theta, persist=persist, stable_m=stable_m, settled=settled)
        walks.measure(
            label,
            lambda rule=rule: Reform(
                make_planner(f"dqn:{a.bundle}", ctx, sc),
                make_planner(a.reference, ctx, sc),
                ctx,
                check_every=a.check_every,
                max_instants=a.max_instants,
                ue_step_m=sc.ue_step_m,
                **rule,
            ),
            "reformations",
        )
    return walks.write()


if __name__ == "__main__":
    raise SystemExit(main())
