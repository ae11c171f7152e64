"""`uavctl replay`: re-score a recorded run (or a tlog) and compare planners on its users."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uavctl.commands._common import (
    PLANNER_HELP,
    InputError,
    add_out,
    check_output,
    check_planners,
    load_scenario_checked,
    make_output,
    refuse,
)

EXIT_NOT_REPRODUCED = 3  # replayed, but recorded values differ from the network model's


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "run_dir", nargs="?", type=Path, default=None, help="run directory written by `uavctl run`"
    )
    parser.add_argument(
        "--planner",
        action="append",
        dest="planners",
        default=[],
        metavar="SPEC",
        help=f"also run this planner offline on the same UEs and fading, repeatable: {PLANNER_HELP}"
        " (default: none, only the re-scoring)",
    )
    add_out(parser, "replay")
    tlog = parser.add_argument_group("replaying a .tlog alone (instead of RUN_DIR)")
    tlog.add_argument(
        "--tlog", type=Path, default=None, help="MAVLink telemetry log (default: none, RUN_DIR)"
    )
    tlog.add_argument(
        "--scenario",
        default=None,
        metavar="NAME|FILE",
        help="with --tlog: the scenario to score it against, a shipped name or a file "
        "(default: none; a run directory names its own)",
    )
    tlog.add_argument(
        "--instants",
        type=int,
        default=None,
        metavar="N",
        help="instants (default: as many as the log covers)",
    )
    tlog.add_argument(
        "--start-s",
        type=float,
        default=None,
        help="vehicle time, s (first vehicle's time_boot_ms / 1000) at which instant 0 starts "
        "(default: once every vehicle has reported a position)",
    )
    tlog.add_argument(
        "--sysid",
        action="append",
        type=int,
        dest="sysids",
        default=None,
        help="system id of UAV 0, 1, … in order, repeatable (default: every vehicle, sorted)",
    )
    tlog.add_argument(
        "--source",
        choices=["auto", "local", "global"],
        default="auto",
        help="LOCAL_POSITION_NED + HOME_POSITION, or GLOBAL_POSITION_INT (default: %(default)s)",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    video = parser.add_argument_group("animation")
    video.add_argument(
        "--animate",
        action="store_true",
        help="also write OUT/animation.mp4 (GIF without ffmpeg): UEs coloured by serving BS, "
        "reported tracks and setpoints, the sum rate beside them; one frame per instant",
    )
    video.add_argument(
        "--animate-format",
        choices=["auto", "mp4", "gif"],
        default="auto",
        help="auto = MP4 when ffmpeg is found (imageio-ffmpeg's or on PATH), else GIF "
        "(default: %(default)s)",
    )
    video.add_argument(
        "--animate-fps", type=float, default=5.0, help="instants per second (default: %(default)s)"
    )


def main(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from uavctl.replay import ReplayError, replay_run, replay_tlog, write_replay_outputs
    from uavctl.scenario import ScenarioError

    if (args.run_dir is None) == (args.tlog is None):
        print("uavctl replay: give either RUN_DIR or --tlog FILE --scenario S", file=sys.stderr)
        return 2
    if args.tlog is not None and args.scenario is None:
        print("uavctl replay: --tlog needs --scenario", file=sys.stderr)
        return 2
    scenario = None
    try:
        if args.run_dir is not None and not args.run_dir.is_dir():
            raise InputError(f"RUN_DIR {args.run_dir}: no such run directory")
        if args.tlog is not None:
            if not args.tlog.is_file():
                raise InputError(f"--tlog {args.tlog}: no such file")
            scenario = load_scenario_checked(args.scenario)
            if args.instants is not None and args.instants < 1:
                raise InputError(f"--instants {args.instants}: must be ≥ 1")
            check_planners(args.planners, scenario)
        check_output(args.out)  # also refuses the run folder itself (it holds the run)
    except InputError as exc:
        return refuse("replay", exc)
    bar = tqdm(disable=args.no_progress, unit="instant", dynamic_ncols=True, desc="planners")
    try:
        if args.run_dir is not None:
            result = replay_run(args.run_dir, args.planners, on_instant=bar.update)
        else:
            assert scenario is not None
            result = replay_tlog(
                args.tlog,
                scenario,
                args.planners,
                instants=args.instants,
                start_s=args.start_s,
                sysids=args.sysids,
                source=args.source,
                on_instant=bar.update,
            )
    except (ReplayError, ScenarioError, ValueError, FileNotFoundError) as exc:
        bar.close()
        print(f"uavctl replay: refused: {exc}", file=sys.stderr)
        return 2
    bar.close()
    try:
        out = make_output(args.out, "replay")
    except InputError as exc:
        return refuse("replay", exc)
    paths = write_replay_outputs(result, out)
    if args.animate:
        from uavctl.plotting.animation import AnimationError, animate_replay

        try:
            video = animate_replay(result, out, args.animate_format, args.animate_fps)
        except (AnimationError, OSError, ValueError) as exc:
            print(f"uavctl replay: animation not written: {exc}", file=sys.stderr)
            return 2
        paths["animation"] = video.path
        print(
            f"animation: {video.frames} frames at {video.fps:g} fps, drawn in "
            f"{video.render_s:.1f} s + {video.encode_s:.1f} s set-up and encoding ({video.writer})"
        )
    ev = result.evaluation
    print(f"scenario {ev.scenario.name} ({ev.scenario.content_hash[:12]}), {ev.instants} instants")
    for note in result.notes:
        print(f"  note: {note}")
    for trace in ev.traces:
        print(f"  {trace.label:>22}: mean sum rate {trace.mean_sum_rate_bps / 1e6:9.2f} Mbit/s")
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    if result.differences:
        print(
            f"uavctl replay: {len(result.differences)} recorded value(s) NOT reproduced "
            f"(see summary.json replay.differences):",
            file=sys.stderr,
        )
        for d in result.differences[:20]:
            print(f"  {d}", file=sys.stderr)
        return EXIT_NOT_REPRODUCED
    if result.source == "run":
        print(f"reproduced: all {ev.instants} recorded sum rates match the network model")
    return 0
