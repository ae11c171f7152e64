"""The one place uavctl touches matplotlib's configuration: backend, figure style, colours.

No global backend is selected (`matplotlib.use` is never called): every figure is a bare
`matplotlib.figure.Figure` on its own Agg canvas, so a caller's pyplot or notebook backend is
left as it was and no display is needed. matplotlib is imported only when a figure is drawn, so
importing uavctl (or uavctl.netmodel) never imports it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from uavctl.io import atomic_savefig

BPS_PER_MBPS = 1e6
SUM_RATE_LABEL = "sum rate (Mbit/s)"
X_EAST_LABEL = "x = east (m)"
Y_NORTH_LABEL = "y = north (m)"
DPI = 110
# Applied (rc_context) while a figure is built and saved: nothing leaks into the caller's rcParams.
STYLE: dict[Any, Any] = {  # keys: matplotlib rcParams names
    "figure.dpi": DPI,
    "savefig.dpi": "figure",
    "figure.constrained_layout.use": True,
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "figure.titlesize": 10,
    "legend.fontsize": 8,
    "legend.framealpha": 0.85,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.0,
    "image.cmap": "viridis",
}
# Base station k (UAVs first, then GBSs, the netmodel's serving_bs index) has colour k of tab10.
BS_PALETTE = "tab10"


def bs_colour(k: int) -> tuple[float, float, float, float]:
    """Colour of base station k (UAV j → j, GBS g → M + g); UEs take their serving BS's colour."""
    import matplotlib

    return tuple(matplotlib.colormaps[BS_PALETTE](int(k) % 10))  # type: ignore[return-value]


def bs_colours(n: int) -> Any:
    """(n, 4) RGBA array: colour of base stations 0..n−1 (index it with serving_bs)."""
    import matplotlib
    import numpy as np

    return matplotlib.colormaps[BS_PALETTE](np.arange(n) % 10)


@contextmanager
def styled() -> Iterator[None]:
    import matplotlib

    with matplotlib.rc_context(STYLE):
        yield


def new_figure(figsize: tuple[float, float], dpi: float | None = None) -> Any:
    """A Figure with its own Agg canvas (call inside `styled()`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


@contextmanager
def figure_to(
    path: str | Path,
    figsize: tuple[float, float],
    nrows: int = 1,
    ncols: int = 1,
    **subplots_kw: Any,
) -> Iterator[tuple[Any, Any]]:
    """`with figure_to(path, (w, h)) as (fig, ax):` draw; the PNG is written atomically on exit
    (nothing is written when the body raises)."""
    with styled():
        fig = new_figure(figsize)
        axes = fig.subplots(nrows, ncols, **subplots_kw)
        yield fig, axes
        atomic_savefig(fig, path)
