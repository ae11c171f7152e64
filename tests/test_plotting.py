"""One plotting module: matplotlib is configured only there, importing uavctl does not import it,
drawing leaves the caller's matplotlib as it was, and the figures carry what they promise."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from uavctl import plotting
from uavctl.evaluation import run_evaluation
from uavctl.plotting import style
from uavctl.plotting.style import DPI, X_EAST_LABEL, Y_NORTH_LABEL
from uavctl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper.toml"


def test_importing_uavctl_does_not_import_matplotlib() -> None:
    modules = [
        "uavctl",
        "uavctl.netmodel",
        "uavctl.cli",
        "uavctl.evaluation",
        "uavctl.replay",
        "uavctl.recording",
        "uavctl.reproduce",
        "uavctl.sweep",
        "uavctl.plotting",
        "uavctl.plotting.animation",
        "uavctl.commands.demo",
        "uavctl.commands.replay",
    ]
    code = (
        "import sys\n"
        + "".join(f"import {m}\n" for m in modules)
        + "print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == "[]"


def test_matplotlib_is_touched_only_in_the_plotting_package() -> None:
    """No copied preamble anywhere: no `matplotlib.use`, no pyplot (global figure manager),
    and outside uavctl/plotting no matplotlib import at all."""
    plotting_dir = ROOT / "uavctl" / "plotting"
    offenders = []
    for path in sorted((ROOT / "uavctl").rglob("*.py")):
        text = path.read_text()
        if re.search(r"matplotlib\.use\(|matplotlib\.pyplot|from matplotlib import pyplot", text):
            offenders.append(f"{path}: matplotlib.use / pyplot")
        if plotting_dir not in path.parents and re.search(
            r"^\s*(import|from) matplotlib", text, re.M
        ):
            offenders.append(f"{path}: imports matplotlib")
    assert offenders == []


def test_drawing_leaves_the_callers_backend_and_rcparams_alone(tmp_path: Path) -> None:
    import matplotlib

    backend = matplotlib.get_backend()
    before = dict(matplotlib.rcParams)
    rate = np.linspace(1.0e9, 1.2e9, 20)
    plotting.plot_sum_rate([("a", rate), ("b", rate * 1.1)], tmp_path / "s.png", "title")
    assert matplotlib.get_backend() == backend
    assert dict(matplotlib.rcParams) == before
    with Image.open(tmp_path / "s.png") as png:
        assert png.size == (8 * DPI, round(4.5 * DPI))


def test_a_failed_figure_writes_nothing(tmp_path: Path) -> None:
    target = tmp_path / "f.png"
    with pytest.raises(ZeroDivisionError), style.figure_to(target, (4, 3)) as (_, ax):
        ax.plot([0, 1], [0, 1])
        _ = 1 / 0
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def evaluation() -> Any:
    scenario = load_scenario(SCENARIO)
    return run_evaluation(scenario, ["fixed", "kmeans"], instants=6, progress=False)


def drawn(monkeypatch: pytest.MonkeyPatch, plot: Any, *args: Any) -> Any:
    """Call `plot(*args)` and return the figure it saved (it is still written)."""
    figures: list[Any] = []
    real = style.atomic_savefig

    def keep(fig: Any, path: Any, **kw: Any) -> None:
        figures.append(fig)
        real(fig, path, **kw)

    monkeypatch.setattr(style, "atomic_savefig", keep)
    plot(*args)
    (fig,) = figures
    return fig


def assert_legend_outside_the_area(fig: Any, area: Any) -> list[str]:
    """The figure's one legend does not overlap the map axes; returns its labels."""
    renderer = fig.canvas.get_renderer()
    (legend,) = fig.legends
    a, b = legend.get_window_extent(renderer), area.get_window_extent(renderer)
    assert a.x1 <= b.x0 or b.x1 <= a.x0 or a.y1 <= b.y0 or b.y1 <= a.y0, (a, b)
    return [t.get_text() for t in legend.get_texts()]


def test_fig3_snapshot_has_axis_units_and_a_legend_of_every_base_station(
    evaluation: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fig = drawn(monkeypatch, plotting.plot_snapshot, evaluation, tmp_path / "fig3.png")
    panels = [ax for ax in fig.axes if ax.get_visible() and ax.axison]
    assert len(panels) == 2  # fixed, kmeans
    for ax in panels:
        assert ax.get_xlabel() == X_EAST_LABEL and ax.get_ylabel() == Y_NORTH_LABEL
    n_uavs = evaluation.scenario.n_uavs
    assert assert_legend_outside_the_area(fig, panels[-1]) == [
        *(f"UAV {j}" for j in range(n_uavs)),
        "GBS",
    ]
    assert (tmp_path / "fig3.png").stat().st_size > 10_000


def test_tracks_legends_hide_no_uav(
    evaluation: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The legend lies outside the area (it used to sit in the upper right, over a UAV)."""
    png = tmp_path / "tracks_density.png"
    fig = drawn(monkeypatch, plotting.plot_tracks_density, evaluation, png)
    area = fig.axes[0]
    labels = assert_legend_outside_the_area(fig, area)
    assert {"fixed", "kmeans"} <= set(labels)
    assert {f"UAV {j}" for j in range(evaluation.scenario.n_uavs)} <= set(labels)
    assert (area.get_xlabel(), area.get_ylabel()) == (X_EAST_LABEL, Y_NORTH_LABEL)
