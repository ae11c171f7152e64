"""A planned route as a feed-forward prior under `dqn-gain-lead-counts`, swept over its two
thresholds without writing bundles: the product's rule (`uavctl.policy.route_prior`, what
`uavctl bundle route-prior` writes), the route from the bundle's start planned on training
walk 101 of the paper scenario (cached), the schedule that walk's quarter shares. Each UAV flies
the route's move where its gain on the present UEs is within `M` points of its best move's,
while the crowd stays within `D` of the schedule (`D` 0: the schedule is never checked); with
`--max-loss-pct-from 400:2`, within 2 points from instant 400 on (`none`: `M` throughout); with
`--off-route-max-loss-pct P`, the bundle's own filter within P points once the route is off
(`none`: the filter's own margin); with `--base-max-loss-pct B`, the bundle's own filter within
B points throughout, on the route and off it until the off-route margin takes over (`none`: its
own, 0.5).

    python bench/route_prior.py --seeds 4 5 6 7 8 9 10 11 12 --route-margin-pct 0.5 1 1.5 2 \
        --max-schedule-distance 0.12
    python bench/route_prior.py --scenario variant:10031 --seeds 1 --stride 25 \
        --route-margin-pct 1 --max-schedule-distance 0 0.12
    python bench/route_prior.py --walks 101-104 --seeds 4 5 6 7 8 9 10 11 12 \
        --route-margin-pct 1 --max-loss-pct-from none 400:2 350:2
    python bench/route_prior.py --scenario variant:10031 --seeds 1 2 --stride 25 --walks 101-104 \
        --route-margin-pct 1 --max-loss-pct-from 400:2 --off-route-max-loss-pct none 0.3 0.2 0.1
"""

from __future__ import annotations

import argparse
import dataclasses

from rule_walks import Walks, parser

from uavctl.planners import PlanningContext
from uavctl.planners.dqn import DQNPlanner
from uavctl.planners.planned_route import parse_walks
from uavctl.policy import PolicyBundle, load_bundle
from uavctl.policy.route_prior import RoutePrior, parse_margin_phases
from uavctl.scenario import load_scenario
from uavctl.train.export import planned_route_prior


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__, "policies/dqn-gain-lead-counts")
    ap.add_argument("--walks", default="101", help="the route's training walks (paper)")
    ap.add_argument("--route-margin-pct", type=float, nargs="+", default=[0.5, 1.0, 2.0])
    ap.add_argument("--max-schedule-distance", type=float, nargs="+", default=[0.12])
    ap.add_argument(
        "--max-loss-pct-from", nargs="+", default=["none"], help="none, or INSTANT:PCT[,…] each"
    )
    ap.add_argument(
        "--off-route-max-loss-pct", nargs="+", default=["none"], help="none, or P points each"
    )
    ap.add_argument(
        "--base-max-loss-pct", nargs="+", default=["none"], help="none, or B points each"
    )
    a = ap.parse_args(argv)
    walks = Walks(ap, a)
    ctx = walks.ctx
    shipped = load_bundle(a.bundle)
    paper = load_scenario("scenarios/paper.toml")
    assert shipped.initial_uav_xy_m is not None and shipped.action_filter is not None
    planned = planned_route_prior(paper, shipped.initial_uav_xy_m, parse_walks(a.walks), 1.0, 1.0)
    for base in a.base_max_loss_pct:
        own = shipped.action_filter
        if base != "none":
            own = dataclasses.replace(own, max_loss_pct=float(base))
        source = dataclasses.replace(shipped, action_filter=own)
        tag = "" if base == "none" else f",base:{base}"
        _sweep(a, walks, ctx, planned, source, tag)
    return walks.write()


def _sweep(
    a: argparse.Namespace,
    walks: Walks,
    ctx: PlanningContext,
    planned: RoutePrior,
    source: PolicyBundle,
    tag: str,
) -> None:
    """Every route setting of the command line over `source`."""
    for m in a.route_margin_pct:
        for d in a.max_schedule_distance:
            for later in a.max_loss_pct_from:
                for off in a.off_route_max_loss_pct:
                    phases = () if later == "none" else parse_margin_phases(later.split(","))
                    # D 0: a distance of 1 is never passed
                    prior = dataclasses.replace(
                        planned, max_loss_pct=m, max_schedule_distance=d or 1.0,
                        max_loss_pct_from=phases,
                        off_route_max_loss_pct=None if off == "none" else float(off),
                    )  # fmt: skip
                    bundle = dataclasses.replace(source, route_prior=prior)
                    label = f"route-prior:{m:g},{d:g}"
                    label += "" if later == "none" else f",from:{later}"
                    label += ("" if off == "none" else f",off:{off}") + tag
                    walks.measure(label, lambda b=bundle: DQNPlanner(ctx, b), "route_moves")


if __name__ == "__main__":
    raise SystemExit(main())
