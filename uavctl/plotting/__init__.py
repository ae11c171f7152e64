"""Every figure uavctl writes, in one place with one style (`uavctl.plotting.style`).

Importing this package does not import matplotlib; drawing a figure does. Animations of a run
are in `uavctl.plotting.animation`.
"""

from uavctl.plotting.maps import (
    plot_run,
    plot_run_tracks,
    plot_snapshot,
    plot_tracking_error,
    plot_tracks_density,
)
from uavctl.plotting.rates import (
    plot_sum_rate,
    plot_sweep,
    plot_training_curve,
    plot_training_curves,
)

__all__ = [
    "plot_run",
    "plot_run_tracks",
    "plot_snapshot",
    "plot_sum_rate",
    "plot_sweep",
    "plot_tracking_error",
    "plot_tracks_density",
    "plot_training_curve",
    "plot_training_curves",
]
