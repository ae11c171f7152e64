"""`uavctl bundle verify|measure PATH`, `merge A B … --out DIR`, `guard|forecast|route-prior|repack
PATH --out DIR`.

`verify` re-measures a bundle's recorded `results` (its sum rates on the walks, horizon and
reference the entry names, the ratios, the baselines) and exits 1 naming every field that does
not reproduce, with both values. `measure` measures them on the bundle now and rewrites them
through the export code path (`uavctl.train.evaluate.record_results`), recording the command.
`merge` writes one bundle that acts as the `dqn-ensemble` of its members
(`uavctl.train.export.merge_bundles`). `guard` writes a copy of a bundle whose greedy move is
chosen only among the moves within a margin of the best immediate gain
(`uavctl.train.export.guard_bundle`, `uavctl.policy.action_filter`). `forecast` writes a copy
that sees each UE at its constant-velocity forecast a few instants ahead
(`uavctl.train.export.forecast_bundle`, `uavctl.policy.ue_forecast`). `route-prior` writes a
copy that flies a route planned on training walks while the crowd keeps to their schedule
(`uavctl.train.export.route_prior_bundle`, `uavctl.policy.route_prior`). `repack` writes a bundle
again in the current storage format (`uavctl.train.export.repack_bundle`: a merged ensemble's
hidden layers as blocks), the same weights and results.
"""

from __future__ import annotations

import argparse
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bundle_command", metavar="ACTION", required=True)
    verify = sub.add_parser(
        "verify", help="re-measure a bundle's recorded results; 1 if any differ"
    )
    verify.add_argument("paths", nargs="+", metavar="PATH", help="bundle directories")
    verify.add_argument(
        "--rtol", type=float, default=None, help="relative tolerance (default: 1e-6)"
    )
    verify.add_argument(
        "--rerun-baselines",
        action="store_true",
        help="re-run k-means too instead of reading its shipped trace (scenarios/references/)",
    )
    verify.add_argument(
        "--quick",
        action="store_true",
        help="re-run only the bundle and fixed; check every ratio against the recorded rates",
    )
    verify.add_argument(
        "--cache-dir", default=None, help="reference traces cache (default: the user cache)"
    )
    merge = sub.add_parser(
        "merge",
        help="several bundles as one: an MLP whose Q is the mean of theirs (dqn-ensemble)",
    )
    merge.add_argument("paths", nargs="+", metavar="PATH", help="member bundles (≥ 2)")
    merge.add_argument("--out", required=True, help="new bundle directory (must not exist)")
    merge.add_argument("--onnx", action="store_true", help="also write policy.onnx")
    guard = sub.add_parser(
        "guard",
        help="a copy of a bundle that moves only within a margin of the best immediate gain",
    )
    guard.add_argument(
        "path", metavar="PATH", help="the bundle to guard (ego v3, or an ego-set v1 deep set)"
    )
    guard.add_argument(
        "--max-loss-pct",
        type=float,
        required=True,
        help="a move may gain at most this many percentage points of the sum rate less than "
        "the UAV's best move now (e.g. 0.5)",
    )
    guard.add_argument(
        "--max-scored-links",
        type=int,
        default=None,
        help="a compute budget: where UAVs × 5 × UEs is above it the moves are not scored and "
        "the network's greedy move is flown (a network that does not read the gains only)",
    )
    guard.add_argument("--out", required=True, help="new bundle directory (must not exist)")
    guard.add_argument("--onnx", action="store_true", help="also write policy.onnx (Q only)")
    forecast = sub.add_parser(
        "forecast",
        help="a copy of a bundle that sees each UE where it will be (constant velocity)",
    )
    forecast.add_argument("path", metavar="PATH", help="the bundle to give the forecast")
    forecast.add_argument(
        "--lead-instants",
        type=int,
        required=True,
        help="each UE is seen this many instants ahead (e.g. 5)",
    )
    forecast.add_argument(
        "--history-instants",
        type=int,
        required=True,
        help="its velocity is its mean over this many past instants (e.g. 10)",
    )
    forecast.add_argument(
        "--move-gains-on",
        choices=["forecast", "present"],
        default="forecast",
        help="score the move gains (network inputs, guard margin) on the forecast UEs or where "
        "the UEs are now (default: forecast)",
    )
    forecast.add_argument(
        "--guard-on",
        choices=["forecast", "present"],
        default=None,
        help="score the action filter's gains apart from the network's (default: as "
        "--move-gains-on)",
    )
    forecast.add_argument("--out", required=True, help="new bundle directory (must not exist)")
    forecast.add_argument("--onnx", action="store_true", help="also write policy.onnx (Q only)")
    route = sub.add_parser(
        "route-prior",
        help="a copy of a bundle that flies a route planned on training walks while the crowd "
        "keeps to their schedule",
    )
    route.add_argument("path", metavar="PATH", help="the bundle to give the route")
    route.add_argument(
        "--walks",
        default="101",
        help="training walk seeds of the bundle's scenario to plan on (101, 101,102, 101-105; "
        "default 101; never the scenario's own walk)",
    )
    route.add_argument(
        "--max-loss-pct",
        type=float,
        required=True,
        help="the route's move is flown where its gain now is within this many percentage "
        "points of the UAV's best move's (e.g. 1)",
    )
    route.add_argument(
        "--max-loss-pct-from",
        nargs="+",
        default=[],
        metavar="INSTANT:PCT",
        help="from INSTANT on, PCT points in place of --max-loss-pct (e.g. 400:2; each INSTANT "
        "after the one before)",
    )
    route.add_argument(
        "--off-route-max-loss-pct",
        type=float,
        default=None,
        metavar="PCT",
        help="once the route is off (the crowd left the schedule), the bundle's own action "
        "filter allows moves within PCT points of the best move's gain in place of its "
        "max_loss_pct (e.g. 0.1; default: the filter's own throughout)",
    )
    route.add_argument(
        "--max-schedule-distance",
        type=float,
        required=True,
        help="off for the rest of the run once the UEs' quarter shares are further than this "
        "(total variation) from the schedule's (e.g. 0.12)",
    )
    route.add_argument("--out", required=True, help="new bundle directory (must not exist)")
    route.add_argument("--cache-dir", default=None, help="where planned routes are cached")
    repack = sub.add_parser(
        "repack", help="a bundle again in the current storage format (same weights and results)"
    )
    repack.add_argument("path", metavar="PATH", help="bundle directory")
    where = repack.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", help="new bundle directory (must not exist)")
    where.add_argument(
        "--in-place", action="store_true", help="replace PATH (atomically; results kept)"
    )
    measure = sub.add_parser("measure", help="measure a bundle's results and store them")
    measure.add_argument("path", metavar="PATH", help="bundle directory")
    measure.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    measure.add_argument("--instants", type=int, default=None, help="default: the scenario's T")
    measure.add_argument(
        "--reference",
        choices=("exhaustive", "gridsearch"),
        default="exhaustive",
        help="exhaustive: the grid exhaustive at every instant, with per-window ratios "
        "(default); gridsearch: iterated best response on the grid",
    )
    measure.add_argument("--window", type=int, default=50, help="instants per window")
    measure.add_argument(
        "--reference-stride",
        type=int,
        default=1,
        help="exhaustive at every k-th instant only, ratios over those instants (default 1)",
    )
    measure.add_argument(
        "--cache-dir", default=None, help="reference traces cache (default: the user cache)"
    )


def _show(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.10g}"
    text = repr(value)
    return text if len(text) < 200 else text[:197] + "..."


def main(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from uavctl.train.export import (
        VERIFY_RTOL,
        BundleVerificationError,
        remeasure_command,
        verify_bundle,
    )

    if args.bundle_command == "merge":
        from uavctl.policy.bundle import BundleError
        from uavctl.train.export import merge_bundles

        command = ["uavctl", "bundle", "merge", *args.paths, "--out", args.out]
        command += ["--onnx"] if args.onnx else []
        try:
            out = merge_bundles(args.paths, args.out, command, write_onnx=args.onnx)
        except (BundleError, ValueError, FileExistsError, FileNotFoundError) as exc:
            print(f"uavctl bundle merge: {exc}", file=sys.stderr)
            return 2
        import json
        from pathlib import Path

        record = json.loads((Path(out) / "policy.json").read_text(encoding="utf-8"))
        n_members = len(record["ensemble"]["members"])
        print(f"{out}: {n_members} members as one bundle (measure: uavctl bundle measure)")
        return 0
    if args.bundle_command == "guard":
        from uavctl.policy.bundle import BundleError
        from uavctl.train.export import guard_bundle

        command = ["uavctl", "bundle", "guard", args.path, "--max-loss-pct"]
        command += [f"{args.max_loss_pct:g}"]
        if args.max_scored_links is not None:
            command += ["--max-scored-links", str(args.max_scored_links)]
        command += ["--out", args.out] + (["--onnx"] if args.onnx else [])
        try:
            out = guard_bundle(
                args.path, args.out, args.max_loss_pct, command, args.onnx,
                max_scored_links=args.max_scored_links,
            )  # fmt: skip
        except (BundleError, ValueError, FileExistsError, FileNotFoundError) as exc:
            print(f"uavctl bundle guard: {exc}", file=sys.stderr)
            return 2
        budget = (
            ""
            if args.max_scored_links is None
            else f" where UAVs × 5 × UEs ≤ {args.max_scored_links:,}, its network's move above"
        )
        print(
            f"{out}: {args.path} within {args.max_loss_pct:g} points of the best move's gain"
            f"{budget} (measure: uavctl bundle measure)"
        )
        return 0
    if args.bundle_command == "forecast":
        from uavctl.policy.bundle import BundleError
        from uavctl.train.export import forecast_bundle

        command = ["uavctl", "bundle", "forecast", args.path]
        command += ["--lead-instants", str(args.lead_instants)]
        command += ["--history-instants", str(args.history_instants)]
        if args.move_gains_on != "forecast":
            command += ["--move-gains-on", args.move_gains_on]
        if args.guard_on is not None:
            command += ["--guard-on", args.guard_on]
        command += ["--out", args.out, *(["--onnx"] if args.onnx else [])]
        try:
            out = forecast_bundle(
                args.path, args.out, args.lead_instants, args.history_instants, command,
                args.onnx, move_gains_on=args.move_gains_on, guard_on=args.guard_on,
            )  # fmt: skip
        except (BundleError, ValueError, FileExistsError, FileNotFoundError) as exc:
            print(f"uavctl bundle forecast: {exc}", file=sys.stderr)
            return 2
        print(
            f"{out}: {args.path} seeing each UE {args.lead_instants} instants ahead at its mean "
            f"velocity over {args.history_instants}, its move gains scored on the "
            f"{args.move_gains_on} UEs, its guard's on the {args.guard_on or args.move_gains_on} "
            "(measure: uavctl bundle measure)"
        )
        return 0
    if args.bundle_command == "route-prior":
        from uavctl.planners.planned_route import parse_walks
        from uavctl.policy.bundle import BundleError
        from uavctl.policy.route_prior import parse_margin_phases
        from uavctl.train.export import route_prior_bundle

        command = ["uavctl", "bundle", "route-prior", args.path, "--walks", args.walks]
        command += ["--max-loss-pct", f"{args.max_loss_pct:g}"]
        if args.max_loss_pct_from:
            command += ["--max-loss-pct-from", *args.max_loss_pct_from]
        command += ["--max-schedule-distance", f"{args.max_schedule_distance:g}"]
        if args.off_route_max_loss_pct is not None:
            command += ["--off-route-max-loss-pct", f"{args.off_route_max_loss_pct:g}"]
        command += ["--out", args.out]
        try:
            walks = parse_walks(args.walks)
            phases = parse_margin_phases(args.max_loss_pct_from)
            out = route_prior_bundle(
                args.path, args.out, walks, args.max_loss_pct, args.max_schedule_distance,
                command, args.cache_dir, phases, args.off_route_max_loss_pct,
            )  # fmt: skip
        except (BundleError, ValueError, FileExistsError, FileNotFoundError) as exc:
            print(f"uavctl bundle route-prior: {exc}", file=sys.stderr)
            return 2
        later = "".join(f", {pct:g} from instant {t}" for t, pct in phases)
        off = args.off_route_max_loss_pct
        off_text = "" if off is None else f"; once off, its own moves within {off:g} points"
        print(
            f"{out}: {args.path} flying the route planned on walks {list(walks)} within "
            f"{args.max_loss_pct:g} points of the best move's gain{later}, while the UEs' quarter "
            f"shares stay within {args.max_schedule_distance:g} of the schedule{off_text} "
            "(measure: uavctl bundle measure)"
        )
        return 0
    if args.bundle_command == "repack":
        from uavctl.policy.bundle import BundleError
        from uavctl.train.export import repack_bundle

        command = ["uavctl", "bundle", "repack", args.path]
        command += ["--in-place"] if args.in_place else ["--out", args.out]
        try:
            out = repack_bundle(args.path, None if args.in_place else args.out, command)
        except (BundleError, ValueError, FileExistsError, FileNotFoundError) as exc:
            print(f"uavctl bundle repack: {exc}", file=sys.stderr)
            return 2
        size = sum(p.stat().st_size for p in Path(out).iterdir())
        print(f"{out}: {args.path} repacked, {size / 1e6:.2f} MB (check: uavctl bundle verify)")
        return 0
    if args.bundle_command == "measure":
        from uavctl.train.evaluate import record_results

        try:
            results = record_results(
                args.path,
                args.seeds,
                args.instants,
                args.reference,
                args.window,
                args.cache_dir,
                reference_stride=args.reference_stride,
            )
        except (ValueError, FileNotFoundError) as exc:
            print(f"uavctl bundle measure: {exc}", file=sys.stderr)
            return 2
        ratio = results.get(f"ratio_to_{results['reference']}")
        print(
            f"{args.path}: {results['mean_sum_rate_bps'] / 1e6:.2f} Mbit/s, "
            f"{ratio:.4f} of {results['reference']} (walks {results['seeds']}, "
            f"T = {results['instants']}) → policy.json results"
        )
        return 0
    status = 0
    for path in args.paths:
        try:
            mismatches, checked = verify_bundle(
                path,
                rtol=args.rtol or VERIFY_RTOL,
                cache_dir=args.cache_dir,
                use_stored=() if args.rerun_baselines else ("kmeans",),
                quick=args.quick,
            )
        except (BundleVerificationError, FileNotFoundError, KeyError) as exc:
            print(f"uavctl bundle verify: {exc}", file=sys.stderr)
            status = max(status, 1)
            continue
        if not mismatches:
            print(f"{path}: OK, {checked} recorded values reproduce")
            continue
        status = 1
        print(f"{path}: {len(mismatches)} of {checked} recorded values do not reproduce:")
        for field, recorded, measured in mismatches:
            print(f"  {field}: recorded {_show(recorded)}, measured {_show(measured)}")
        results = json.loads((Path(path) / "policy.json").read_text()).get("results", {})
        print(f"  re-measure and rewrite them with: {' '.join(remeasure_command(path, results))}")
    return status
