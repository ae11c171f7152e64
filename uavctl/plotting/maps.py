"""Figures over the area: association snapshot (Fig. 3), UAV tracks, tracking error of a run."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uavctl.plotting.style import (
    BPS_PER_MBPS,
    X_EAST_LABEL,
    Y_NORTH_LABEL,
    bs_colour,
    bs_colours,
    figure_to,
)

if TYPE_CHECKING:
    from uavctl.evaluation import EvaluationResult
    from uavctl.recording import RunRecord

DENSITY_BINS = 60
# flown track solid, up to three alternatives each with its own dash
TRACK_STYLES = ("-", "--", ":", "-.")
UAV_MARKER, GBS_MARKER = "^", "s"


def _area_axes(ax: Any, width_m: float | None, height_m: float | None) -> None:
    if width_m and height_m:
        ax.set_xlim(0, width_m)
        ax.set_ylim(0, height_m)
    ax.set_aspect("equal")
    ax.set_xlabel(X_EAST_LABEL)
    ax.set_ylabel(Y_NORTH_LABEL)


def bs_legend_handles(n_uavs: int, n_gbs: int) -> list[Any]:
    """Legend proxies: one marker per base station in its colour (UEs take that colour)."""
    from matplotlib.lines import Line2D

    handles = [
        Line2D(
            [], [], ls="", marker=UAV_MARKER, ms=9, mfc=bs_colour(j), mec="black", label=f"UAV {j}"
        )
        for j in range(n_uavs)
    ]
    handles += [
        Line2D(
            [],
            [],
            ls="",
            marker=GBS_MARKER,
            ms=8,
            mfc=bs_colour(n_uavs + g),
            mec="black",
            label="GBS" if n_gbs == 1 else f"GBS {g}",
        )
        for g in range(n_gbs)
    ]
    return handles


def plot_snapshot(result: EvaluationResult, path: str | Path, instant: int | None = None) -> None:
    """Fig. 3: UEs coloured by serving BS at one instant (default: mid-window), a panel per
    planner that transmits."""
    s = result.scenario
    k = result.instants // 2 if instant is None else instant
    traces = [t for t in result.traces if t.transmits] or result.traces
    n = len(traces)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    n_uav, n_gbs = s.n_uavs, len(s.gbs_xy_m)
    colours = bs_colours(n_uav + n_gbs)
    ue = result.trajectory[k]
    with figure_to(path, (4.2 * cols, 4.2 * rows + 0.6), rows, cols, squeeze=False) as (fig, axes):
        for ax, trace in zip(axes.ravel(), traces, strict=False):
            ax.scatter(ue[:, 0], ue[:, 1], c=colours[np.asarray(trace.serving_bs[k], int)], s=6)
            for j in range(n_uav):
                x, y = trace.uav_xy_m[k, j]
                ax.scatter(
                    [x],
                    [y],
                    marker=UAV_MARKER,
                    s=120,
                    color=colours[j],
                    edgecolors="black",
                    zorder=3,
                )
            for g, (x, y) in enumerate(s.gbs_xy_m):
                ax.scatter(
                    [x],
                    [y],
                    marker=GBS_MARKER,
                    s=120,
                    color=colours[n_uav + g],
                    edgecolors="black",
                    zorder=3,
                )
            _area_axes(ax, s.width_m, s.height_m)
            ax.set_title(
                f"{trace.label}: {trace.sum_rate_bps[k] / BPS_PER_MBPS:.0f} Mbit/s", fontsize=9
            )
        for ax in axes.ravel()[n:]:
            ax.axis("off")
        fig.suptitle(
            f"Association at instant {k} of {s.name}: {ue.shape[0]} UEs, colour = serving BS"
        )
        fig.legend(
            handles=bs_legend_handles(n_uav, n_gbs),
            loc="outside lower center",
            ncol=n_uav + n_gbs,
        )


def plot_tracks_density(result: EvaluationResult, path: str | Path) -> None:
    """UAV tracks (flown first, up to three alternatives) over a 2-D histogram of all UE
    positions of the horizon; the legend sits outside the area so it hides no track."""
    from matplotlib.lines import Line2D

    s = result.scenario
    traces = result.traces[: len(TRACK_STYLES)]
    with figure_to(path, (7.2, 7.0)) as (fig, ax):
        ue = result.trajectory.reshape(-1, 2)
        hist = ax.hist2d(
            ue[:, 0],
            ue[:, 1],
            bins=DENSITY_BINS,
            range=[[0, s.width_m], [0, s.height_m]],
            cmap="Greys",
            cmin=1,
        )
        fig.colorbar(
            hist[3],
            ax=ax,
            shrink=0.8,
            label=f"UEs per cell, summed over {result.instants} instants",
        )
        ax.grid(False)
        for k, trace in enumerate(traces):
            for j in range(s.n_uavs):
                xy = trace.uav_xy_m[:, j]
                ax.plot(
                    xy[:, 0],
                    xy[:, 1],
                    TRACK_STYLES[k],
                    color=bs_colour(j),
                    lw=1.6 if k == 0 else 0.9,
                    alpha=1.0 if k == 0 else 0.7,
                )
                if k == 0:
                    ax.plot(xy[0, 0], xy[0, 1], "o", color=bs_colour(j), ms=5)
                    ax.plot(xy[-1, 0], xy[-1, 1], UAV_MARKER, color=bs_colour(j), ms=8, mec="k")
        for x, y in s.gbs_xy_m:
            ax.plot(x, y, GBS_MARKER, color="black", ms=8)
        _area_axes(ax, s.width_m, s.height_m)
        ax.set_title(f"UAV tracks over the UE density — {s.name}")
        handles = [
            Line2D(
                [],
                [],
                ls=TRACK_STYLES[k],
                color="0.2",
                lw=1.6 if k == 0 else 0.9,
                label=t.label,
            )
            for k, t in enumerate(traces)
        ]
        handles += [
            Line2D([], [], ls="-", color=bs_colour(j), lw=2.5, label=f"UAV {j}")
            for j in range(s.n_uavs)
        ]
        handles += [
            Line2D([], [], ls="", marker="o", color="0.3", ms=5, label="start"),
            Line2D([], [], ls="", marker=UAV_MARKER, color="0.3", mec="k", ms=8, label="end"),
            Line2D([], [], ls="", marker=GBS_MARKER, color="black", ms=8, label="GBS"),
        ]
        fig.legend(handles=handles, loc="outside lower center", ncol=4)


def plot_tracking_error(record: RunRecord, path: str | Path) -> None:
    """Per UAV: commanded vs reported x/y/z over the instants, and the 3-D tracking error."""
    reported, commanded = record.positions(), record.positions("cmd")
    t = record.instants
    n = record.n_uavs
    with figure_to(path, (10, 2.6 * n + 0.5), n, 2, squeeze=False, sharex=True) as (fig, axes):
        for j in range(n):
            ax = axes[j, 0]
            for a, (axis, colour) in enumerate(zip("xyz", ("C0", "C1", "C2"), strict=True)):
                ax.plot(t, reported[:, j, a], "-", color=colour, label=f"{axis} reported")
                ax.plot(t, commanded[:, j, a], ":", color=colour, label=f"{axis} commanded")
            ax.set_ylabel(f"UAV {j} position (m)")
            if j == 0:
                ax.legend(fontsize=7, ncol=3)
            err = np.linalg.norm(reported[:, j] - commanded[:, j], axis=1)
            ax = axes[j, 1]
            ax.plot(t, err, ".-", color="C3")
            ax.set_ylabel("tracking error (m)")
        axes[-1, 0].set_xlabel("instant (reported at its end)")
        axes[-1, 1].set_xlabel("instant (reported at its end)")
        fig.suptitle(
            "Commanded (dotted) vs reported (solid) x/y/z per UAV; right: 3-D distance between them"
        )


def plot_run_tracks(record: RunRecord, path: str | Path) -> None:
    """A run's reported tracks (·) and setpoints (×) per UAV over the last instant's UEs."""
    from matplotlib.lines import Line2D

    scenario = record.run.get("scenario", {})
    gbs = record.run.get("gbs_xy_m", [])
    reported, commanded = record.positions(), record.positions("cmd")
    with figure_to(path, (6.6, 7.2)) as (fig, ax):
        handles = []
        if record.ue_xy_m is not None and len(record.ue_xy_m):
            last = record.ue_xy_m[-1]
            ax.scatter(last[:, 0], last[:, 1], s=3, c="0.6")
            handles.append(
                Line2D([], [], ls="", marker=".", color="0.6", label="UEs (last instant)")
            )
        for j in range(record.n_uavs):
            colour = bs_colour(j)
            ax.plot(reported[:, j, 0], reported[:, j, 1], marker=".", color=colour)
            ax.plot(commanded[:, j, 0], commanded[:, j, 1], "x", color=colour, alpha=0.6)
            handles.append(Line2D([], [], marker=".", color=colour, label=f"UAV {j}"))
        for x, y in gbs:
            ax.plot(x, y, GBS_MARKER, color="black", ms=7)
        if gbs:
            handles.append(Line2D([], [], ls="", marker=GBS_MARKER, color="k", ms=7, label="GBS"))
        handles += [
            Line2D([], [], ls="-", marker=".", color="0.3", label="reported"),
            Line2D([], [], ls="", marker="x", color="0.3", label="setpoint"),
        ]
        _area_axes(ax, scenario.get("width_m"), scenario.get("height_m"))
        ax.set_title("reported tracks (·) and setpoints (×)")
        fig.legend(handles=handles, loc="outside lower center", ncol=4)


def plot_run(record: RunRecord, out_dir: str | Path | None = None) -> list[Path]:
    """A run directory's sum_rate.png (per instant, reported positions) and tracks.png."""
    from uavctl.plotting.rates import plot_sum_rate
    from uavctl.recording import SUM_RATE_PNG, TRACKS_PNG

    out = Path(out_dir) if out_dir is not None else record.path
    label = record.run.get("planner", {}).get("label", "planner")
    name = record.run.get("scenario", {}).get("name", "")
    plot_sum_rate(
        [(label, record.column("sum_rate_bps"))],
        out / SUM_RATE_PNG,
        f"{name}: flight in the loop, sum rate at the reported positions",
        instants=record.instants,
    )
    plot_run_tracks(record, out / TRACKS_PNG)
    return [out / SUM_RATE_PNG, out / TRACKS_PNG]
