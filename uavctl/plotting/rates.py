"""Sum rate over time (eval, replay, reproduce Fig. 5, a run), training curves (Fig. 4), sweeps."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.plotting.style import BPS_PER_MBPS, SUM_RATE_LABEL, figure_to

MARKERS_UP_TO_POINTS = 60  # short series (a demo run) get a marker per instant
MOVING_MEAN_PARTS = 20  # the training curve's moving mean spans 1/20 of the episodes
Scalars = Mapping[str, Sequence[tuple[int, float]]]  # `uavctl.train.dqn.read_scalars`


def draw_sum_rate(
    ax: Any,
    series: Sequence[tuple[str, np.ndarray]],
    instants: np.ndarray | None = None,
) -> None:
    """One line per (label, sum rate in bit/s per instant); the mean (Mbit/s) in the legend."""
    for label, rate_bps in series:
        rate = np.asarray(rate_bps, dtype=float) / BPS_PER_MBPS
        x = np.arange(len(rate)) if instants is None else instants
        marker = "." if len(rate) <= MARKERS_UP_TO_POINTS else None
        ax.plot(x, rate, marker=marker, ms=4, label=f"{label} ({np.nanmean(rate):.0f})")
    from matplotlib.ticker import MaxNLocator

    ax.set_xlabel("instant")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel(SUM_RATE_LABEL)
    ax.legend(title="method (mean Mbit/s)", title_fontsize=8)


def plot_sum_rate(
    series: Sequence[tuple[str, np.ndarray]],
    path: str | Path,
    title: str,
    instants: np.ndarray | None = None,
) -> None:
    """Sum rate per instant, one line per method (`uavctl eval`, replay, reproduce Fig. 5, run)."""
    with figure_to(path, (8, 4.5)) as (_, ax):
        draw_sum_rate(ax, series, instants)
        ax.set_title(title)


def draw_training_curve(ax: Any, scalars: Scalars) -> None:
    """Per-episode sum rate (faint), its moving mean, greedy eval and validation sum rates."""
    ep = scalars.get("charts/episode_sum_rate_bps", [])
    if ep:
        x = np.array([e for e, _ in ep])
        y = np.array([v for _, v in ep]) / BPS_PER_MBPS
        k = len(y) // MOVING_MEAN_PARTS
        if k > 1:  # faint per-episode line under its moving mean
            ax.plot(x, y, lw=0.5, alpha=0.35, label="training episode (ε-greedy)")
            ax.plot(x[k - 1 :], np.convolve(y, np.ones(k) / k, mode="valid"), label=f"mean of {k}")
        else:  # too few episodes for a mean: each one shown
            ax.plot(x, y, ".-", label="training episode (ε-greedy)")
    for name, fmt, label in (
        ("charts/eval_sum_rate_bps", "o-", "greedy, eval walk"),
        ("charts/val_sum_rate_bps", "s-", "greedy, validation"),
    ):
        points = scalars.get(name, [])
        if points:
            ax.plot(
                [e for e, _ in points],
                [v / BPS_PER_MBPS for _, v in points],
                fmt,
                ms=3,
                label=label,
            )
    ax.set_xlabel("training episode")
    ax.set_ylabel("mean sum rate over the episode (Mbit/s)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend()


def plot_training_curve(scalars: Scalars, path: str | Path, title: str) -> None:
    """Sum rate vs training episode (the paper's Fig. 4) of one training run."""
    with figure_to(path, (7, 4)) as (_, ax):
        draw_training_curve(ax, scalars)
        ax.set_title(title)


def plot_training_curves(
    sources: Sequence[tuple[str, Scalars | None]], path: str | Path, title: str
) -> None:
    """Fig. 4 for several bundles, one panel each; None = no training scalars found."""
    with figure_to(path, (6 * len(sources), 4), 1, len(sources), squeeze=False) as (fig, axes):
        for ax, (name, scalars) in zip(axes.ravel(), sources, strict=True):
            ax.set_title(name)
            if scalars is None:
                ax.set_xlabel("training episode")
                ax.set_ylabel("mean sum rate over the episode (Mbit/s)")
                ax.text(
                    0.5,
                    0.5,
                    "no training scalars found\n(bundle ships no training_scalars.csv,\n"
                    "its runs/ directory is absent; use --train)",
                    ha="center",
                    va="center",
                    transform=ax.transAxes,
                )
                continue
            draw_training_curve(ax, scalars)
        fig.suptitle(title)


def plot_sweep(rows: list[dict[str, Any]], refs: list[str], path: str | Path, title: str) -> None:
    """`uavctl sweep`: mean ± std sum rate of the DQN per setting, reference planners as marks."""
    with figure_to(path, (max(6.0, 1.2 * len(rows) + 2), 4.5)) as (_, ax):
        if rows:
            x = np.arange(len(rows))
            ax.bar(
                x,
                [r["mean_bps"] / BPS_PER_MBPS for r in rows],
                yerr=[r["std_bps"] / BPS_PER_MBPS for r in rows],
                capsize=3,
                label="DQN bundle",
            )
            for k, ref in enumerate(refs):
                ax.scatter(
                    x,
                    [r[f"{ref}_bps"] / BPS_PER_MBPS for r in rows],
                    marker="_^v"[k % 3],
                    s=200,
                    zorder=3,
                    label=ref,
                )
            labels = [f"{r['setting_id'].split('~')[0]}\n{Path(r['scenario']).stem}" for r in rows]
            ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=7)
            lo = min([r["mean_bps"] for r in rows] + [r[f"{x}_bps"] for r in rows for x in refs])
            ax.set_ylim(bottom=0.9 * lo / BPS_PER_MBPS)
        ax.grid(False, axis="x")
        ax.set_ylabel(SUM_RATE_LABEL)
        ax.set_title(f"Sweep {title}: sum rate per setting (mean ± std over seeds)")
        if rows:
            ax.legend()


def plot_distil_rounds(rounds: Sequence[Mapping[str, Any]], path: str | Path, title: str) -> None:
    """A distillation's rounds (`uavctl.train.fleet_distil`): the student's validation sum rate
    over the teacher's, and the share of rows where it picks the teacher's move."""
    x = list(range(len(rounds)))
    labels = [str(r["round"]) for r in rounds]
    with figure_to(path, (6, 3.6)) as (_, ax):
        ax.plot(x, [r["val_ratio_to_teacher"] for r in rounds], "o-", label="validation / teacher")
        acc = [(i, r["train_accuracy"]) for i, r in enumerate(rounds) if "train_accuracy" in r]
        if acc:
            ax.plot(*zip(*acc, strict=True), "s--", label="teacher's move (training rows)")
        ax.set_xticks(x, labels)
        ax.set_xlabel("round (0: the teacher flies; then the student)")
        ax.set_ylabel("ratio")
        ax.legend()
        ax.set_title(title)
