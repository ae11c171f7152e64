"""Ratios of a planner's sum rate to a reference's: over the full horizon and per window.

A mean over T = 500 instants can hide a phase where a planner falls far behind (the crowd's
dispersal, say); per-window ratios (default 50 instants) show it. A window's ratio is the
planner's mean sum rate in the window over the reference's mean in the same window; the last
window may be shorter. Used by `uavctl eval` and `uavctl.train.evaluate`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

DEFAULT_WINDOW = 50


def window_bounds(instants: int, window: int = DEFAULT_WINDOW) -> list[tuple[int, int]]:
    """[(start, end)) windows covering 0..instants (the last one may be shorter)."""
    if window < 1:
        raise ValueError(f"window must be ≥ 1 instant, got {window}")
    return [(a, min(a + window, instants)) for a in range(0, instants, window)]


def window_ratios(
    rates_bps: Sequence[float] | np.ndarray,
    reference_bps: Sequence[float] | np.ndarray,
    window: int = DEFAULT_WINDOW,
) -> list[dict[str, float]]:
    """Per window: {start, end, ratio} of mean(rates) / mean(reference) over [start, end)."""
    r = np.asarray(rates_bps, dtype=np.float64)
    ref = np.asarray(reference_bps, dtype=np.float64)
    if r.shape != ref.shape:
        raise ValueError(f"rates {r.shape} and reference {ref.shape} differ in length")
    return [
        {"start": a, "end": b, "ratio": float(r[a:b].mean() / ref[a:b].mean())}
        for a, b in window_bounds(len(r), window)
    ]


def mean_window_ratios(per_seed: Sequence[list[dict[str, float]]]) -> list[dict[str, float]]:
    """Window ratios averaged over seeds (same windows for every seed)."""
    first = per_seed[0]
    return [
        {
            "start": w["start"],
            "end": w["end"],
            "ratio": float(np.mean([seed[k]["ratio"] for seed in per_seed])),
        }
        for k, w in enumerate(first)
    ]


def plot_window_ratios(
    series: dict[str, list[dict[str, float]]], path: str | Path, title: str, reference: str
) -> None:
    """One step line per planner: its ratio to the reference in every window (PNG)."""
    from uavctl.plotting.style import figure_to

    with figure_to(path, (8, 4.5)) as (_, ax):
        for label, windows in series.items():
            if not windows:
                continue
            edges = [w["start"] for w in windows] + [windows[-1]["end"]]
            values = [w["ratio"] for w in windows]
            ax.stairs(values, edges, label=f"{label} (min {min(values):.3f})", linewidth=1.2)
        ax.axhline(1.0, color="black", linewidth=0.6)
        ax.set_xlabel("instant")
        ax.set_ylabel(f"mean sum rate / {reference}")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
